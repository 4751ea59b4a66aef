site_name: hocbf-swarm
site_description: Decentralized HOCBF multi-robot control, one OS process per robot, over Eclipse Zenoh
docs_dir: docs
strict: true
nav:
  - Home: index.md
  - Design: design.md
  - The control law: control-law.md
  - Network faults, estimators and time: network.md
  - Safety in crowds: crowds.md
  - Formations and topologies: formations.md
  - Robot models: models.md
  - A hostile network: security.md
  - Crashes, kills and an overloaded host: crashes.md
  - Scale: scale.md
  - Commands: commands.md
  - What a run produces: outputs.md
  - Results and benchmarks: benchmarks.md
  - Testing your idea: testing.md
  - Extending: extending.md
  - Development: development.md
