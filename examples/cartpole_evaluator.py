#!/usr/bin/env python3
"""A cart-pole evaluator for `ephe drive`, in pure Python (standard library only).

It speaks ephe's evaluator protocol (docs/protocol.md): one JSON request per line on
stdin, {"id", "generation", "attempt", "seed", "params"}, and one JSON reply per line on
stdout, {"id", "return"} or {"id", "invalid": true, "reason"}.

The cart-pole is the one of TASKS.md section 2, written again here: Gymnasium's equations
and explicit Euler order, noise N(0, 0.01^2) on xdot and N(0, 0.001^2) on thetadot added
after each step, reward exp(-x'Qx - R u^2) with Q = diag(1, 0.1, 1, 0.1), R = 0.01,
termination at |x| >= 2.4 or |theta| >= 0.7, at most 1000 steps, policy u = theta . x.

    python3 cartpole_evaluator.py              # one noisy episode per request, start and
                                               # noise from random.Random(seed)
    python3 cartpole_evaluator.py --protocol   # noise off, the mean over the 10 fixed
                                               # starts: the same number as
                                               # `ephe evaluate --task cartpole`
Options for testing ephe's fault handling: --invalid-every K (attempt 0 of every K-th
candidate is reported invalid), --crash-after K (exit after K replies), --garbage-after K,
--hang-after K.
"""

import argparse
import json
import math
import random
import sys
import time

G, M_CART, M_POLE, L, DT = 9.8, 1.0, 0.1, 0.5, 0.02
Q = (1.0, 0.1, 1.0, 0.1)
R = 0.01


def episode(gains, x0, theta0, rng=None, max_steps=1000):
    """One episode from (x0, 0, theta0, 0); returns the sum of rewards."""
    x, xdot, theta, thetadot = x0, 0.0, theta0, 0.0
    total = M_CART + M_POLE
    ret = 0.0
    for _ in range(max_steps):
        state = (x, xdot, theta, thetadot)
        u = 0.0
        for k, s in zip(gains, state):
            u += k * s
        cost = 0.0
        for q, s in zip(Q, state):
            cost += q * s * s
        ret += math.exp(-cost - R * u * u)
        sin, cos = math.sin(theta), math.cos(theta)
        temp = (u + M_POLE * L * thetadot * thetadot * sin) / total
        theta_acc = (G * sin - cos * temp) / (L * (4.0 / 3.0 - M_POLE * cos * cos / total))
        x_acc = temp - M_POLE * L * theta_acc * cos / total
        x, xdot, theta, thetadot = (
            x + DT * xdot,
            xdot + DT * x_acc,
            theta + DT * thetadot,
            thetadot + DT * theta_acc,
        )
        if rng is not None:
            xdot += 0.01 * rng.gauss(0.0, 1.0)
            thetadot += 0.001 * rng.gauss(0.0, 1.0)
        finite = math.isfinite(xdot) and math.isfinite(thetadot)
        if not (abs(x) < 2.4 and abs(theta) < 0.7 and finite):
            break
    return ret


def protocol(gains):
    """TASKS.md's deterministic evaluation: noise off, 10 fixed starts."""
    total = 0.0
    for k in range(10):
        total += episode(gains, -0.45 + 0.1 * k, -0.18 + 0.04 * ((3 * k) % 10))
    return total / 10


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--protocol", action="store_true")
    ap.add_argument("--invalid-every", type=int, default=0)
    ap.add_argument("--crash-after", type=int, default=0)
    ap.add_argument("--garbage-after", type=int, default=0)
    ap.add_argument("--hang-after", type=int, default=0)
    args = ap.parse_args()
    replies = 0
    for line in sys.stdin:
        if not line.strip():
            continue
        req = json.loads(line)
        if args.crash_after and replies >= args.crash_after:
            sys.exit(3)
        if args.garbage_after and replies >= args.garbage_after:
            print("this is not json", flush=True)
            continue
        if args.hang_after and replies >= args.hang_after:
            time.sleep(3600)
        if args.invalid_every and req["attempt"] == 0 and req["id"] % args.invalid_every == 0:
            reply = {"id": req["id"], "invalid": True, "reason": "simulated fall off the table"}
        elif args.protocol:
            reply = {"id": req["id"], "return": protocol(req["params"])}
        else:
            rng = random.Random(req["seed"])
            x0 = 0.5 * (2.0 * rng.random() - 1.0)
            theta0 = 0.2 * (2.0 * rng.random() - 1.0)
            reply = {"id": req["id"], "return": episode(req["params"], x0, theta0, rng)}
        print(json.dumps(reply), flush=True)
        replies += 1


if __name__ == "__main__":
    main()
