from clf_rig.cli import main

raise SystemExit(main())
