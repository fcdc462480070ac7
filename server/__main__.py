"""`python -m server` is `retrace`."""

from server.cli import main

raise SystemExit(main())
