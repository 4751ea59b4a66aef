from hocbf_swarm.cli import main

raise SystemExit(main())
