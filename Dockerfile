# One image for every role: the world and each robot run `swarm world` / `swarm agent`.
# It copies every folder pyproject.toml maps into the package (tests/test_packaging.py checks).
FROM python:3.11-slim
WORKDIR /app
COPY pyproject.toml README.md ./
COPY hocbf_swarm hocbf_swarm
COPY geometry geometry
COPY spec spec
COPY protocol protocol
COPY agents agents
COPY world world
COPY models models
COPY scenarios scenarios
RUN pip install --no-cache-dir .
ENTRYPOINT ["swarm"]
