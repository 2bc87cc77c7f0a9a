#!/usr/bin/env python3
"""MuJoCo peer of `hoi-gpu bench physics` and `hoi-gpu sim stand`.

Loads the MJCF written by `hoi-gpu export mjcf` (the "MuJoCo loads it" check: body and joint
counts, total mass), optionally adds a free box object in front of the humanoid, and steps it at
the model's dt (1/120 s) with the same PD law: each ball joint's stiffness/damping are the PD gains,
applied by MuJoCo as a joint spring toward `qpos_spring` (the PD target; here the rest pose) with
the damping integrated implicitly (`implicitfast`). Prints one JSON object per line with the
fields of `hoi-gpu bench physics --json` plus `fell` and `min_root_height_m`.

Set-up (outside the repository):  python3 -m venv /work/venv-mujoco && /work/venv-mujoco/bin/pip install mujoco
Run:  hoi-gpu export mjcf --out /tmp/humanoid.xml
      /work/venv-mujoco/bin/python benches/peers/mujoco_step.py --mjcf /tmp/humanoid.xml --steps 4000
"""
import argparse
import json
import sys
import time

import mujoco

FALL_DROP_M = 0.3  # same rule as hoi-gpu's `sim stand`
POLICY_SUBSTEPS = 4  # 120 Hz physics, 30 Hz policy


def with_box(xml: str, half_extents, mass: float, x: float) -> str:
    hx, hy, hz = half_extents
    # The exported model sets inertiafromgeom="false": give the box its inertia explicitly.
    ixx, iyy, izz = (mass / 3 * (hy * hy + hz * hz), mass / 3 * (hx * hx + hz * hz), mass / 3 * (hx * hx + hy * hy))
    body = (f'<body name="object" pos="{x} 0 {hz}"><freejoint name="object_root"/>'
            f'<inertial pos="0 0 0" mass="{mass}" diaginertia="{ixx} {iyy} {izz}"/>'
            f'<geom name="object" type="box" size="{hx} {hy} {hz}" contype="3" conaffinity="3"/></body>')
    if "</worldbody>" not in xml:
        sys.exit("error: the MJCF has no </worldbody>")
    return xml.replace("</worldbody>", body + "\n  </worldbody>", 1)


def check_model(m: mujoco.MjModel) -> None:
    free = sum(1 for j in range(m.njnt) if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE)
    ball = sum(1 for j in range(m.njnt) if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_BALL)
    if ball != 23 or free < 1:
        sys.exit(f"error: expected a free root and 23 ball joints, MuJoCo loaded {free} free and {ball} ball joints")


def run(m: mujoco.MjModel, steps: int, has_object: bool) -> dict:
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    pelvis = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "pelvis")
    rest = float(d.xpos[pelvis][2])
    lowest = rest
    start, cpu_start = time.perf_counter(), time.process_time()
    for _ in range(steps):
        mujoco.mj_step(m, d)
        lowest = min(lowest, float(d.xpos[pelvis][2]))
    seconds = time.perf_counter() - start
    cpu = time.process_time() - cpu_start
    return {
        "engine": f"mujoco {mujoco.__version__}", "envs": 1, "threads": 1, "object": has_object,
        "policy_steps": steps // POLICY_SUBSTEPS, "seconds": seconds,
        "us_per_physics_step": seconds * 1e6 / steps, "cpu_us_per_physics_step": cpu * 1e6 / steps,
        "env_steps_per_s": steps / seconds,
        "policy_steps_per_s": steps / POLICY_SUBSTEPS / seconds,
        "fell": lowest < rest - FALL_DROP_M, "min_root_height_m": lowest, "rest_root_height_m": rest,
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--mjcf", required=True)
    p.add_argument("--steps", type=int, default=1200, help="physics steps per run (1200 = 10 s)")
    p.add_argument("--box", type=float, nargs=4, metavar=("HX", "HY", "HZ", "MASS"), default=[0.15, 0.125, 0.125, 2.0],
                   help="object box half extents (m) and mass (kg); default: the catalogue's smallbox")
    a = p.parse_args()
    try:
        xml = open(a.mjcf).read()
    except OSError as e:
        sys.exit(f"error: cannot read {a.mjcf}: {e}")
    for has_object in (False, True):
        text = with_box(xml, a.box[:3], a.box[3], 0.7) if has_object else xml
        m = mujoco.MjModel.from_xml_string(text)
        check_model(m)
        row = run(m, a.steps, has_object)
        row["bodies"] = m.nbody - 1
        row["mass_kg"] = float(sum(m.body_mass))
        print(json.dumps(row))


if __name__ == "__main__":
    main()
