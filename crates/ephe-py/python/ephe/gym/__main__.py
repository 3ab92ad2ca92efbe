"""``python -m ephe.gym``: see :mod:`ephe.gym._cli`."""

from ._cli import main

raise SystemExit(main())
