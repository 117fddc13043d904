"""``python -m cspr.soak``: see cspr.soak.run."""

from cspr.soak.run import main

raise SystemExit(main())
