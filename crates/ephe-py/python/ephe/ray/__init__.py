"""``ephe.ray``: a generation's episodes on a Ray cluster (``pip install "ephe[ray]"``).

Each Ray actor builds its evaluator once (your factory: a gymnasium environment with a
policy, a simulator, a robot's client) and evaluates candidates sent to it with their
episode seeds, so the results are the same for any number of actors, in any order, with
any retries::

    import ephe
    import ephe.ray
    from ephe.gym import GymObjective

    ephe.ray.init_local(num_cpus=2)       # or ray.init(address="auto") on a cluster
    opt = ephe.EPHE(initial_mean=[0.0] * 10, initial_std=1.0, seed=1)
    result = ephe.ray.optimize(lambda: GymObjective("CartPole-v1"), opt, generations=30,
                               checkpoint="run.json", target=500)

- :func:`optimize`: the library's generation loop (:func:`ephe.optimize`) with the
  episodes on an :class:`ActorPool`; checkpoints after every generation, resumes.
- :class:`ActorPool`: the actors, the replacement of dead or hung ones.
- :func:`init_local`: a private Ray cluster in this process, listening on 127.0.0.1 only.
- ``python -m ephe.ray --env CartPole-v1 --method ephe``: the command line (see
  ``docs/distributed.md``).
"""

from __future__ import annotations

from ._pool import ActorPool, Outcome, PoolError, import_ray, init_local, shutdown_local
from ._run import EVAL_GENERATION, KILL_ENV, RayResult, optimize, rows_from_log

__all__ = [
    "EVAL_GENERATION",
    "KILL_ENV",
    "ActorPool",
    "Outcome",
    "PoolError",
    "RayResult",
    "import_ray",
    "init_local",
    "optimize",
    "rows_from_log",
    "shutdown_local",
]
