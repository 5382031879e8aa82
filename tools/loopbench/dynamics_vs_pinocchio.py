"""torqueloop's dynamics beside Pinocchio's, on the same URDF, in one run.

    target/pyenv/bin/python tools/loopbench/dynamics_vs_pinocchio.py LOOPBENCH ARM [ARM ...]

(`tests/python-env.sh` makes target/pyenv with `pin` and `example-robot-data`.) Each ARM is
`PATH` or `PATH@TIP`; `erd:PATH` is under example-robot-data's robots directory.

Pinocchio is timed through its Python API (`rnea`, `crba`, `aba`, `computeGeneralizedGravity`,
`computeCoriolisMatrix`, `computeJointTorqueRegressor`) over a ring of random states, and the
cost of an empty Python call with the same arguments is measured and subtracted, as the
comparison asks; what is left still carries the binding's argument conversion, so Pinocchio's
figures are upper bounds of its C++ cost. torqueloop is timed by `loopbench dynamics --json`
(Rust, the same algorithms the plant and the laws call). The ratio is torqueloop / Pinocchio:
below 1 is faster.
"""

import json
import math
import os
import subprocess
import sys
import sysconfig
import time

import numpy as np
import pinocchio as pin

ERD = os.path.join(sysconfig.get_paths()["purelib"], "cmeel.prefix", "share", "example-robot-data", "robots")
STATES = 256
CALLS = 100_000
PASSES = 5


def reduced(urdf, tip):
    full = pin.buildModelFromUrdf(urdf)
    path, j = [], full.frames[full.getFrameId(tip)].parentJoint
    while j != 0:
        path.append(j)
        j = full.parents[j]
    lock = [j for j in range(1, full.njoints) if j not in path]
    return pin.buildReducedModel(full, lock, pin.neutral(full)) if lock else full


def per_call(f, args):
    """Median seconds per call of f over the ring of argument tuples."""
    best = []
    for _ in range(PASSES):
        start = time.perf_counter()
        for k in range(CALLS):
            f(*args[k % STATES])
        best.append((time.perf_counter() - start) / CALLS)
    best.sort()
    return best[len(best) // 2]


def empty4(a, b, c, d, e=None):
    pass


def main():
    loopbench, arms = sys.argv[1], sys.argv[2:]
    rows = []
    for spec in arms:
        urdf, _, tip = spec.partition("@")
        if urdf.startswith("erd:"):
            urdf = os.path.join(ERD, urdf[4:])
        cmd = [loopbench, "dynamics", "--robot", urdf, "--json"] + (["--tip", tip] if tip else [])
        ours = json.loads(subprocess.run(cmd, check=True, capture_output=True, text=True).stdout)
        meta = json.loads(
            subprocess.run(
                [os.path.join(os.path.dirname(loopbench), "torqueloop"), "model", "--robot", urdf, "--json"]
                + (["--tip", tip] if tip else []),
                check=True,
                capture_output=True,
                text=True,
            ).stdout
        )
        model = reduced(urdf, meta["tip"])
        data = model.createData()
        rng = np.random.default_rng(1)
        states = []
        for _ in range(STATES):
            q = pin.randomConfiguration(model)
            v = rng.uniform(-2, 2, model.nv)
            a = rng.uniform(-5, 5, model.nv)
            states.append((model, data, q, v, a))
        empty = per_call(empty4, states)
        three = [(m, d, q) for (m, d, q, _, _) in states]
        four = [(m, d, q, v) for (m, d, q, v, _) in states]
        pin_times = {
            "rnea": per_call(pin.rnea, states),
            "crba": per_call(pin.crba, three),
            "forward_dynamics": per_call(pin.aba, states),
            "gravity": per_call(pin.computeGeneralizedGravity, three),
            "coriolis_matrix": per_call(pin.computeCoriolisMatrix, four),
            "regressor": per_call(pin.computeJointTorqueRegressor, states),
        }
        row = {"arm": os.path.basename(urdf) + (f"@{tip}" if tip else ""), "dof": ours["dof"], "empty_call_ns": empty * 1e9}
        for k, t in pin_times.items():
            p_ns = max(t - empty, 0.0) * 1e9
            row[k] = {"torqueloop_ns": ours[f"{k}_ns"], "pinocchio_ns": p_ns, "ratio": ours[f"{k}_ns"] / p_ns if p_ns else math.inf}
        rows.append(row)
    print(f"Pinocchio {pin.__version__} through Python, minus an empty Python call; torqueloop through loopbench dynamics.")
    print(f"{'arm':<28} {'N':>2} {'algorithm':<17} {'torqueloop':>11} {'Pinocchio':>11} {'ratio':>6}")
    for row in rows:
        for k in ["rnea", "crba", "forward_dynamics", "gravity", "coriolis_matrix", "regressor"]:
            r = row[k]
            print(f"{row['arm']:<28} {row['dof']:>2} {k:<17} {r['torqueloop_ns']:>8.0f} ns {r['pinocchio_ns']:>8.0f} ns {r['ratio']:>6.2f}")
        print(f"{'':<28} {'':>2} {'(empty call)':<17} {'':>11} {row['empty_call_ns']:>8.0f} ns")
    if os.environ.get("JSON_OUT"):
        with open(os.environ["JSON_OUT"], "w") as f:
            json.dump(rows, f, indent=1)


if __name__ == "__main__":
    main()
