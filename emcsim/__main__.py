"""``python -m emcsim`` runs the command-line interface."""

from emcsim.cli import main

raise SystemExit(main())
