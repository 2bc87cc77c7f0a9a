#!/usr/bin/env python3
"""Convert OMOMO's (FullBodyManipulation) joblib pickles to one .npz file per sequence.

hoi-gpu is written in Rust, which cannot read Python pickles; this script (numpy + joblib only)
turns the public release files `train_diffusion_manip_seq_joints24.p` and
`test_diffusion_manip_seq_joints24.p` into plain .npz files that
`hoi-gpu data import-omomo --input DIR --out DATASET` reads.

Usage:
    python3 tools/omomo_to_npz.py PICKLE [PICKLE ...] --out DIR

Each sequence becomes DIR/<seq_name>.npz (np.savez_compressed) with these keys, in OMOMO's own
units and axes (z-up world; the rest offsets in the SMPL-X body's own frame, y up, facing +z):

    seq_name      str, 0-d      sub<k>_<object>_<idx>, e.g. sub3_largebox_012
    gender        str, 0-d      male / female / neutral
    betas         (16,)         SMPL-X shape coefficients
    trans         (T, 3)        SMPL-X root translation; pelvis joint = trans - trans2joint
    root_orient   (T, 3)        pelvis rotation, axis-angle (rad)
    pose_body     (T, 63)       21 body joint rotations relative to their parents, axis-angle
    rest_offsets  (24, 3)       joint offsets from the parent joint at rest (m, body frame)
    trans2joint   (3,)          offset from the pelvis joint to `trans`
    obj_trans     (T, 3)        object translation (OMOMO stores T x 3 x 1; squeezed here)
    obj_rot       (T, 3, 3)     object rotation matrix
    obj_scale     (T,)          object scale: world vertex = obj_scale * obj_rot @ v + obj_trans
    obj_com_pos   (T, 3)        object centre position as stored by OMOMO
    obj_bottom_trans, obj_bottom_rot, obj_bottom_scale
                                optional, same shapes: the lower part of mop and vacuum

Floating-point arrays are written as float32. The script checks every shape and stops with a
message naming the sequence and the field when one is missing or malformed.
"""

import argparse
import os
import sys

import joblib
import numpy as np

REQUIRED = ["seq_name", "betas", "gender", "trans", "root_orient", "pose_body", "rest_offsets",
            "trans2joint", "obj_trans", "obj_rot", "obj_scale", "obj_com_pos"]
OPTIONAL = ["obj_bottom_trans", "obj_bottom_rot", "obj_bottom_scale"]


def expected_shape(key, frames):
    """Shape a field must have once converted (None for the string fields)."""
    shapes = {
        "betas": (16,), "trans": (frames, 3), "root_orient": (frames, 3), "pose_body": (frames, 63),
        "rest_offsets": (24, 3), "trans2joint": (3,), "obj_trans": (frames, 3),
        "obj_rot": (frames, 3, 3), "obj_scale": (frames,), "obj_com_pos": (frames, 3),
        "obj_bottom_trans": (frames, 3), "obj_bottom_rot": (frames, 3, 3), "obj_bottom_scale": (frames,),
    }
    return shapes.get(key)


def convert_sequence(record):
    """One pickle record (a dict of arrays) -> (seq_name, dict of npz arrays)."""
    missing = [k for k in REQUIRED if k not in record]
    name = str(record.get("seq_name", "<unnamed>"))
    if missing:
        raise ValueError(f"sequence {name}: missing field(s) {', '.join(missing)}")
    frames = int(np.asarray(record["trans"]).shape[0])
    out = {"seq_name": np.array(name), "gender": np.array(str(record["gender"]))}
    for key in REQUIRED[1:] + OPTIONAL:
        if key == "gender" or key not in record:
            continue
        value = np.asarray(record[key], dtype=np.float64)
        want = expected_shape(key, frames)
        # OMOMO stores betas as 1 x 16 and obj_trans as T x 3 x 1.
        if value.size == int(np.prod(want)):
            value = value.reshape(want)
        if value.shape != want:
            raise ValueError(f"sequence {name}: field {key} has shape {value.shape}, expected {want}")
        if not np.all(np.isfinite(value)):
            raise ValueError(f"sequence {name}: field {key} contains NaN or infinite values")
        out[key] = value.astype(np.float32)
    return name, out


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("pickles", nargs="+", help="OMOMO *_diffusion_manip_seq_joints24.p files")
    parser.add_argument("--out", required=True, help="folder for the .npz files (created if missing)")
    args = parser.parse_args(argv)
    os.makedirs(args.out, exist_ok=True)
    written = 0
    for path in args.pickles:
        data = joblib.load(path)
        records = data.values() if isinstance(data, dict) else data
        for record in records:
            try:
                name, arrays = convert_sequence(record)
            except ValueError as e:
                sys.exit(f"error: {path}: {e}")
            if "/" in name or name.startswith("."):
                sys.exit(f"error: {path}: sequence name {name!r} is not a plain file name")
            target = os.path.join(args.out, name + ".npz")
            tmp = os.path.join(args.out, "." + name + ".tmp.npz")
            np.savez_compressed(tmp, **arrays)
            os.replace(tmp, target)
            written += 1
        print(f"{path}: converted, {written} sequences so far")
    print(f"wrote {written} .npz files to {args.out}")


if __name__ == "__main__":
    main()
