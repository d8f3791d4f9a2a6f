from granular.cli import main

raise SystemExit(main())
