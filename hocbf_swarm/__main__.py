"""`python -m hocbf_swarm`: the `swarm` command (hocbf_swarm/cli.py)."""

from hocbf_swarm.cli import main

raise SystemExit(main())
