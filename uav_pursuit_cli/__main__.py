"""``python -m uav_pursuit_cli``: the same as the ``uav-pursuit`` console script."""

from .main import main

raise SystemExit(main())
