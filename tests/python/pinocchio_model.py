"""Checks `torqueloop model` against Pinocchio (PyPI `pin`) on URDF arms.

    python pinocchio_model.py TORQUELOOP STATES SEED ARM [ARM ...]

Each ARM is `PATH` or `PATH@TIP`; a PATH that starts with `erd:` is taken under PyPI
`example-robot-data`'s robots directory. For each arm this script

1. asks torqueloop for the arm (`torqueloop model --robot PATH [--tip TIP] --json`);
2. builds the same arm in Pinocchio from the URDF on its own: the joints from the root to the
   tip, every other joint locked at zero (`buildReducedModel`), and checks that the joints are
   the ones torqueloop chose;
3. draws STATES random states within the joint limits (continuous or unlimited joints in
   [-pi, pi]; q̇ in [-2, 2]; q̈ in [-5, 5]) and evaluates both;
4. prints, per arm, the largest relative error |a - b| / (1 + |b|) of each quantity: gravity,
   the mass matrix, C(q, q̇) q̇, inverse dynamics, the regressor's inertial columns (Pinocchio's
   computeJointTorqueRegressor), regressor · parameters against RNEA plus the URDF's damping,
   and the parameters themselves (Pinocchio's toDynamicParameters, and model.damping).

The thresholds are the Rust test's; this script only measures.
"""

import json
import math
import os
import subprocess
import sys
import sysconfig
import tempfile

import numpy as np
import pinocchio as pin

ERD = os.path.join(sysconfig.get_paths()["purelib"], "cmeel.prefix", "share", "example-robot-data", "robots")


def rel(a, b):
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    assert a.shape == b.shape, (a.shape, b.shape)
    return float(np.max(np.abs(a - b) / (1.0 + np.abs(b)))) if a.size else 0.0


def ours(torqueloop, urdf, tip, states=None):
    cmd = [torqueloop, "model", "--robot", urdf, "--json"]
    if tip:
        cmd += ["--tip", tip]
    if states is not None:
        cmd += ["--states", states]
    out = subprocess.run(cmd, capture_output=True, text=True)
    if out.returncode != 0:
        raise SystemExit(f"torqueloop model failed on {urdf}: {out.stderr}")
    return json.loads(out.stdout)


def pinocchio_arm(urdf, tip, joints):
    full = pin.buildModelFromUrdf(urdf)
    frame = full.getFrameId(tip)
    if frame >= len(full.frames):
        raise SystemExit(f"Pinocchio has no frame {tip} in {urdf}")
    path, j = [], full.frames[frame].parentJoint
    while j != 0:
        path.append(full.names[j])
        j = full.parents[j]
    path.reverse()
    if path != joints:
        raise SystemExit(f"{urdf}: Pinocchio's chain to {tip} is {path}, torqueloop's {joints}")
    lock = [full.getJointId(n) for n in list(full.names)[1:] if n not in joints]
    model = pin.buildReducedModel(full, lock, pin.neutral(full)) if lock else full
    if list(model.names)[1:] != joints:
        raise SystemExit(f"{urdf}: reduced model has joints {list(model.names)[1:]}")
    return model


def configuration(model, q):
    """Pinocchio's q for joint angles q: (cos, sin) for its unbounded (continuous) joints."""
    out = []
    for joint, angle in zip(list(model.joints)[1:], q):
        if joint.nq == 2:
            out += [math.cos(angle), math.sin(angle)]
        else:
            out.append(angle)
    return np.array(out)


def check(torqueloop, spec, count, rng):
    urdf, _, tip = spec.partition("@")
    if urdf.startswith("erd:"):
        urdf = os.path.join(ERD, urdf[4:])
    meta = ours(torqueloop, urdf, tip or None)
    n, joints = meta["dof"], meta["joints"]
    model = pinocchio_arm(urdf, meta["tip"], joints)
    data = model.createData()
    states = []
    for _ in range(count):
        q = []
        for d in meta["joint_details"]:
            lo = d["lower"] if d["lower"] is not None else -math.pi
            hi = d["upper"] if d["upper"] is not None else math.pi
            q.append(float(rng.uniform(lo, hi)))
        states.append({"q": q, "dq": list(rng.uniform(-2, 2, n)), "ddq": list(rng.uniform(-5, 5, n))})
    with tempfile.NamedTemporaryFile("w", suffix=".json", delete=False) as f:
        json.dump(states, f)
        states_file = f.name
    try:
        answer = ours(torqueloop, urdf, tip or None, states_file)
    finally:
        os.unlink(states_file)
    theta = np.array(answer["parameters"])
    reference = np.concatenate([model.inertias[i].toDynamicParameters() for i in range(1, model.njoints)])
    worst = {
        "parameters": rel(theta[: 10 * n], reference),
        "damping": rel(theta[10 * n :], model.damping),
    }
    for s in answer["states"]:
        q, v, a = configuration(model, s["q"]), np.array(s["dq"]), np.array(s["ddq"])
        g = pin.computeGeneralizedGravity(model, data, q)
        m = pin.crba(model, data, q)
        m = np.triu(m) + np.triu(m, 1).T
        tau = pin.rnea(model, data, q, v, a)
        cdq = pin.rnea(model, data, q, v, np.zeros(n)) - g
        y = pin.computeJointTorqueRegressor(model, data, q, v, a)
        ours_y = np.array(s["regressor"])
        found = {
            "gravity": rel(s["gravity"], g),
            "mass_matrix": rel(s["mass_matrix"], m),
            "coriolis": rel(s["coriolis"], cdq),
            "inverse_dynamics": rel(s["inverse_dynamics"], tau),
            "regressor": rel(ours_y[:, : 10 * n], y),
            "regressor_theta": rel(ours_y @ theta, tau + model.damping * v),
            "friction": rel(s["friction"], model.damping * v),
        }
        for k, e in found.items():
            worst[k] = max(worst.get(k, 0.0), e)
    return {"arm": spec, "dof": n, "tip": meta["tip"], "states": len(answer["states"]), "worst": worst}


def main():
    torqueloop, count, seed, arms = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), sys.argv[4:]
    rng = np.random.default_rng(seed)
    print(json.dumps({"pinocchio": pin.__version__, "arms": [check(torqueloop, a, count, rng) for a in arms]}))


if __name__ == "__main__":
    main()
