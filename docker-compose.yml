# The default case study as seven containers: one world (hosting the Zenoh router on
# tcp/0.0.0.0:7447) and five robots connecting to it by service name. The run directory is
# written to ./runs/compose on the host.
#
#   docker compose up --build --abort-on-container-exit
#
# Multicast scouting is off (it does not cross Docker bridges); every endpoint is explicit.
x-robot: &robot
  build: .
  depends_on: [world]
  environment:
    PYTHONUNBUFFERED: "1"

services:
  world:
    build: .
    command: ["world", "--scenario", "/app/scenarios/case_study.toml", "--run-id", "compose",
              "--out", "/runs/compose", "--mode", "router", "--listen", "tcp/0.0.0.0:7447"]
    volumes: ["./runs:/runs"]
    environment:
      PYTHONUNBUFFERED: "1"
  robot0:
    <<: *robot
    command: ["agent", "--id", "0", "--scenario", "/app/scenarios/case_study.toml", "--run-id", "compose",
              "--mode", "client", "--connect", "tcp/world:7447"]
  robot1:
    <<: *robot
    command: ["agent", "--id", "1", "--scenario", "/app/scenarios/case_study.toml", "--run-id", "compose",
              "--mode", "client", "--connect", "tcp/world:7447"]
  robot2:
    <<: *robot
    command: ["agent", "--id", "2", "--scenario", "/app/scenarios/case_study.toml", "--run-id", "compose",
              "--mode", "client", "--connect", "tcp/world:7447"]
  robot3:
    <<: *robot
    command: ["agent", "--id", "3", "--scenario", "/app/scenarios/case_study.toml", "--run-id", "compose",
              "--mode", "client", "--connect", "tcp/world:7447"]
  robot4:
    <<: *robot
    command: ["agent", "--id", "4", "--scenario", "/app/scenarios/case_study.toml", "--run-id", "compose",
              "--mode", "client", "--connect", "tcp/world:7447"]
