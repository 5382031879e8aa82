#!/usr/bin/env python3
"""An external controller in Python: a saturated PD with gravity compensation on the paper's arm.

    torqueloop run --controller external --mode lockstep &   # the default configuration
    python3 clients/python/examples/pd_controller.py

It tracks the paper's desired trajectory (eq. 30, the configs' [trajectory]):
qd(t) = (π/2 + sin ωt, cos ωt), ω = 1.2 rad/s, with t = seq · Ts, and computes

    u = sat_T( g(q) + sat_M( Kp (qd − q) + Kd (q̇d − q̇) ) )

g(q) = (θ6 sin q1 + θ7 sin(q1 + q2), θ7 sin(q1 + q2)) the arm's gravity torque (θ of the
configs' [arm]), M the PD part's bound and T the drives' limits ([board].torque_limit): every
command stays within what the drives can produce. The commands carry the external variant
number (255), so the supervisor and the report show the law as "external".

It speaks the plant's one hard path, the blackboards (its commands on the board of source 1,
``ipc.active_source``); a plant started by hand (``torqueloop-plant``) serves it as well. The
controller ends when the plant does.
"""

import argparse
import json
import math
import os
import sys

try:
    import torqueloop_client as tl
except ImportError:  # run from a checkout without `pip install ./clients/python`
    sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "src"))
    import torqueloop_client as tl

#: The paper's arm (configs/paper-*.toml, [arm].theta): θ6, θ7 are the gravity terms.
THETA = (2.351, 0.084, 0.102, 2.288, 0.175, 38.465, 1.825)
#: The drives' limits T (N·m), [board].torque_limit.
TORQUE_LIMIT = (150.0, 15.0)


def floats(text):
    values = [float(x) for x in text.split(",")]
    if len(values) != 2:
        raise argparse.ArgumentTypeError(f"expected two comma-separated numbers, got {text!r}")
    return values


def clip(x, bound):
    return max(-bound, min(bound, x))


def pd_law(kp, kd, bound, omega=1.2, theta=THETA, limit=TORQUE_LIMIT):
    """The law: (sample, t) → Output(u, q̄)."""
    t6, t7 = theta[5], theta[6]

    def law(sample, t):
        if sample.dof != 2:
            raise RuntimeError(
                f"this PD law is the paper's 2-joint arm's; the plant's arm has {sample.dof} joints"
            )
        s, c = math.sin(omega * t), math.cos(omega * t)
        qd = (math.pi / 2 + s, c)
        dqd = (omega * c, -omega * s)
        q, dq = sample.q, sample.dq
        s12 = math.sin(q[0] + q[1])
        gravity = (t6 * math.sin(q[0]) + t7 * s12, t7 * s12)
        u = []
        for i in range(2):
            pd = clip(kp[i] * (qd[i] - q[i]) + kd[i] * (dqd[i] - dq[i]), bound[i])
            u.append(clip(gravity[i] + pd, limit[i]))
        return tl.Output(u=u, error=[q[0] - qd[0], q[1] - qd[1]])

    return law


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--instance", default=tl.DEFAULT_INSTANCE, help="ipc.instance of the plant")
    p.add_argument("--source-id", type=int, default=tl.DEFAULT_SOURCE_ID, help="command source id")
    p.add_argument("--period-s", type=float, default=tl.DEFAULT_PERIOD_S, help="loop.period_s")
    p.add_argument("--kp", type=floats, default=[1500.0, 300.0], help="Kp per joint")
    p.add_argument("--kd", type=floats, default=[150.0, 10.0], help="Kd per joint")
    p.add_argument("--bound", type=floats, default=[85.0, 8.5], help="bound M of the PD part (N·m)")
    p.add_argument("--cycles", type=int, default=None, help="stop after this many commands")
    p.add_argument(
        "--startup-timeout-s", type=float, default=10.0, help="wait this long for a plant"
    )
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    p.add_argument(
        "--no-status",
        action="store_true",
        help="publish no ControllerStatus (optional for an external law: docs/protocol.md)",
    )
    args = p.parse_args(argv)

    law = pd_law(args.kp, args.kd, args.bound)
    controller = tl.Controller(
        args.instance,
        source_id=args.source_id,
        period_s=args.period_s,
        publish_status=not args.no_status,
    )
    try:
        with controller:
            stats = controller.run(
                law, cycles=args.cycles, startup_timeout_s=args.startup_timeout_s
            )
    except KeyboardInterrupt:
        return 130
    except (TimeoutError, RuntimeError) as e:
        print(f"pd_controller: {e}", file=sys.stderr)
        return 1
    summary = {
        "answered": stats.answered,
        "first_seq": stats.first_seq,
        "last_seq": stats.last_seq,
        "resends_ignored": stats.resends_ignored,
        "not_active": stats.not_active,
        "version_refused": stats.version_refused,
        "ended": stats.ended,
        "wall_s": round(stats.wall_s, 3),
    }
    if args.json:
        print(json.dumps(summary))
    else:
        print(
            f"pd_controller: answered {stats.answered} samples "
            f"(seq {stats.first_seq}…{stats.last_seq}), "
            f"ignored {stats.resends_ignored} re-sends; {stats.ended}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
