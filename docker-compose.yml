# The default case study as seven containers: one world (hosting the Zenoh router on
# tcp/0.0.0.0:7447) and five robots connecting to it by service name. The run directory is
# written to ./runs/compose on the host.
#
#   docker compose up --build --abort-on-container-exit
#
# A router mesh instead (the `mesh` profile: tests/test_mesh_runs.py's deployment): a core
# router, an edge router connected to it, the world a client of the core and five robots
# clients of the edge, so every message crosses the inter-router link:
#
#   docker compose --profile mesh up --build --abort-on-container-exit \
#       credentials-mesh router edge-router world-mesh mesh-robot0 mesh-robot1 mesh-robot2 mesh-robot3 mesh-robot4
#
# Multicast scouting is off (it does not cross Docker bridges); every endpoint is explicit.
# Security is on (the scenario's default): a one-shot `credentials` service writes one
# credentials file per identity (mode 0600) into the `secrets` volume, and every process
# mounts it read-only and passes its own file with --credentials. (Every container can read
# every file of the volume here; on separate hosts, give each host only its own file.)
x-robot: &robot
  build: .
  depends_on:
    world: {condition: service_started}
    credentials: {condition: service_completed_successfully}
  volumes: ["secrets:/secrets:ro"]
  environment:
    PYTHONUNBUFFERED: "1"

x-mesh-robot: &mesh-robot
  profiles: [mesh]
  build: .
  depends_on:
    edge-router: {condition: service_started}
    world-mesh: {condition: service_started}
  volumes: ["mesh-secrets:/secrets:ro"]
  environment:
    PYTHONUNBUFFERED: "1"

services:
  credentials:
    build: .
    command: ["credentials", "/secrets", "--robots", "5"]
    volumes: ["secrets:/secrets"]
  world:
    build: .
    depends_on:
      credentials: {condition: service_completed_successfully}
    command: ["world", "--scenario", "/app/scenarios/case_study.toml", "--run-id", "compose",
              "--out", "/runs/compose", "--mode", "router", "--listen", "tcp/0.0.0.0:7447",
              "--credentials", "/secrets/world.json"]
    volumes: ["./runs:/runs", "secrets:/secrets:ro"]
    environment:
      PYTHONUNBUFFERED: "1"
  robot0:
    <<: *robot
    command: ["agent", "--id", "0", "--scenario", "/app/scenarios/case_study.toml", "--run-id", "compose",
              "--mode", "client", "--connect", "tcp/world:7447", "--credentials", "/secrets/robot-0.json"]
  robot1:
    <<: *robot
    command: ["agent", "--id", "1", "--scenario", "/app/scenarios/case_study.toml", "--run-id", "compose",
              "--mode", "client", "--connect", "tcp/world:7447", "--credentials", "/secrets/robot-1.json"]
  robot2:
    <<: *robot
    command: ["agent", "--id", "2", "--scenario", "/app/scenarios/case_study.toml", "--run-id", "compose",
              "--mode", "client", "--connect", "tcp/world:7447", "--credentials", "/secrets/robot-2.json"]
  robot3:
    <<: *robot
    command: ["agent", "--id", "3", "--scenario", "/app/scenarios/case_study.toml", "--run-id", "compose",
              "--mode", "client", "--connect", "tcp/world:7447", "--credentials", "/secrets/robot-3.json"]
  robot4:
    <<: *robot
    command: ["agent", "--id", "4", "--scenario", "/app/scenarios/case_study.toml", "--run-id", "compose",
              "--mode", "client", "--connect", "tcp/world:7447", "--credentials", "/secrets/robot-4.json"]

  # -- the mesh profile ---------------------------------------------------------------------
  credentials-mesh:
    profiles: [mesh]
    build: .
    command: ["credentials", "/secrets", "--robots", "5", "--routers", "2"]
    volumes: ["mesh-secrets:/secrets"]
  router:
    profiles: [mesh]
    build: .
    depends_on:
      credentials-mesh: {condition: service_completed_successfully}
    command: ["router", "--listen", "tcp/0.0.0.0:7447", "--credentials", "/secrets/router-0.json",
              "--run-id", "compose", "--robots", "5", "--routers", "2"]
    volumes: ["mesh-secrets:/secrets:ro"]
  edge-router:
    profiles: [mesh]
    build: .
    depends_on:
      router: {condition: service_started}
    command: ["router", "--listen", "tcp/0.0.0.0:7447", "--connect", "tcp/router:7447",
              "--credentials", "/secrets/router-1.json", "--run-id", "compose", "--robots", "5", "--routers", "2"]
    volumes: ["mesh-secrets:/secrets:ro"]
  world-mesh:
    profiles: [mesh]
    build: .
    depends_on:
      router: {condition: service_started}
    command: ["world", "--scenario", "/app/scenarios/case_study.toml", "--run-id", "compose",
              "--out", "/runs/compose-mesh", "--mode", "client", "--connect", "tcp/router:7447",
              "--credentials", "/secrets/world.json"]
    volumes: ["./runs:/runs", "mesh-secrets:/secrets:ro"]
    environment:
      PYTHONUNBUFFERED: "1"
  mesh-robot0:
    <<: *mesh-robot
    command: ["agent", "--id", "0", "--scenario", "/app/scenarios/case_study.toml", "--run-id", "compose",
              "--mode", "client", "--connect", "tcp/edge-router:7447", "--credentials", "/secrets/robot-0.json"]
  mesh-robot1:
    <<: *mesh-robot
    command: ["agent", "--id", "1", "--scenario", "/app/scenarios/case_study.toml", "--run-id", "compose",
              "--mode", "client", "--connect", "tcp/edge-router:7447", "--credentials", "/secrets/robot-1.json"]
  mesh-robot2:
    <<: *mesh-robot
    command: ["agent", "--id", "2", "--scenario", "/app/scenarios/case_study.toml", "--run-id", "compose",
              "--mode", "client", "--connect", "tcp/edge-router:7447", "--credentials", "/secrets/robot-2.json"]
  mesh-robot3:
    <<: *mesh-robot
    command: ["agent", "--id", "3", "--scenario", "/app/scenarios/case_study.toml", "--run-id", "compose",
              "--mode", "client", "--connect", "tcp/edge-router:7447", "--credentials", "/secrets/robot-3.json"]
  mesh-robot4:
    <<: *mesh-robot
    command: ["agent", "--id", "4", "--scenario", "/app/scenarios/case_study.toml", "--run-id", "compose",
              "--mode", "client", "--connect", "tcp/edge-router:7447", "--credentials", "/secrets/robot-4.json"]

volumes:
  secrets: {}
  mesh-secrets: {}
