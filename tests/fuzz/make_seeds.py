#!/usr/bin/env python3
"""Seed corpora for the parser fuzzers: python3 tests/fuzz/make_seeds.py DIR
writes DIR/ply/ (ASCII, binary little and big endian PLY with mixed property types and a quad)
DIR/inst/ (a TRII file: one mesh, two placements) and DIR/obj/ (two shapes, a quad, negative
and v/vt/vn indices)."""
import os
import struct
import sys

out = sys.argv[1] if len(sys.argv) > 1 else "fuzz-seeds"
os.makedirs(f"{out}/ply", exist_ok=True)
os.makedirs(f"{out}/inst", exist_ok=True)
os.makedirs(f"{out}/obj", exist_ok=True)
quad = [(0, 0, 0), (1, 0, 0), (0, 1, 0), (1, 1, 0)]

with open(f"{out}/ply/ascii.ply", "w") as f:
    f.write("ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\n"
            "element face 2\nproperty list uchar int vertex_indices\nend_header\n")
    f.write("".join(f"{x} {y} {z}\n" for x, y, z in quad) + "3 0 1 2\n4 0 1 3 2\n")
for fmt, e in (("binary_little_endian", "<"), ("binary_big_endian", ">")):
    head = (f"ply\nformat {fmt} 1.0\ncomment seed\nelement vertex 4\nproperty double x\nproperty float y\n"
            "property float z\nproperty uchar red\nelement face 2\nproperty list uchar uint vertex_index\n"
            "property int flags\nend_header\n").encode()
    body = b"".join(struct.pack(e + "dffB", *v, 7) for v in quad)
    body += struct.pack(e + "BIIIi", 3, 0, 1, 2, 5) + struct.pack(e + "BIIIIi", 4, 0, 1, 3, 2, 6)
    with open(f"{out}/ply/{fmt}.ply", "wb") as f:
        f.write(head + body)

inst = b"TRII" + struct.pack("<IQ", 1, 1) + struct.pack("<QQ", 4, 2)
inst += b"".join(struct.pack("<fff", *v) for v in quad) + struct.pack("<6I", 0, 1, 2, 1, 3, 2)
inst += struct.pack("<Q", 2)
for t in (0.0, 5.0):
    inst += struct.pack("<I12f", 0, 1, 0, 0, t, 0, 1, 0, 0, 0, 0, -1, 0)  # the second one mirrored
with open(f"{out}/inst/seed.inst", "wb") as f:
    f.write(inst)

with open(f"{out}/obj/seed.obj", "w") as f:
    f.write("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nvn 0 0 1\nvt 0 0\no a\nf 1 2 3\n"
            "f 1/1/1 2/1/1 4/1/1 3/1/1\ng b\nf -1 -2 -3\n")
