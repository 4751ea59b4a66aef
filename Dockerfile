# One image for every role: the world and each robot run `swarm world` / `swarm agent`.
FROM python:3.11-slim
WORKDIR /app
COPY pyproject.toml README.md ./
COPY protocol protocol
COPY agents agents
COPY world world
COPY swarm swarm
COPY scenarios scenarios
RUN pip install --no-cache-dir .
ENTRYPOINT ["swarm"]
