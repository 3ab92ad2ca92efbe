"""``python -m ephe.ray``: an alias of ``python -m ephe.gym --ray`` (see
:mod:`ephe.gym._cli`): one gymnasium task, one method, its episodes on Ray actors
(``--address local``, the default, starts a private cluster on 127.0.0.1 only)."""

from __future__ import annotations


def main(argv: list[str] | None = None) -> int:
    """Runs ``python -m ephe.gym`` with Ray on (``--no-ray`` turns it off); returns the exit
    code.

    Args:
        argv: the flags (default ``sys.argv[1:]``).
    """
    from ..gym._cli import main as gym_main

    return gym_main(argv, prog="python -m ephe.ray", ray_default=True)
