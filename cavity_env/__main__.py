"""``python -m cavity_env``: the same command as the ``cavity-env`` console script."""

from cavity_env.cli import main

raise SystemExit(main())
