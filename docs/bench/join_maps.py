#!/usr/bin/env python3
"""Two copies of a ROS map side by side, joined by a corridor: a 100 m-class map for
step-time measurements, made from a shared map (nothing is committed but this script).

Usage: python3 docs/bench/join_maps.py MAP.pgm OUT_DIR [--resolution 0.05]
Writes OUT_DIR/joined.pgm and OUT_DIR/joined.yaml (origin 0, trinary thresholds of
map_server). The corridor is 24 cells wide, in the band of rows where the map's free
space comes closest to its right and left edges; its cells are written free (254).
"""
import pathlib
import sys


def read_pgm(path):
    data = pathlib.Path(path).read_bytes()
    pos, tokens = 0, []
    while len(tokens) < 4:
        while data[pos:pos + 1].isspace():
            pos += 1
        if data[pos:pos + 1] == b"#":
            while data[pos:pos + 1] != b"\n":
                pos += 1
            continue
        start = pos
        while not data[pos:pos + 1].isspace():
            pos += 1
        tokens.append(data[start:pos])
    if tokens[0] != b"P5" or int(tokens[3]) != 255:
        sys.exit(f"{path}: expected a binary 8-bit PGM (P5, maxval 255)")
    w, h = int(tokens[1]), int(tokens[2])
    pixels = data[pos + 1:pos + 1 + w * h]
    if len(pixels) != w * h:
        sys.exit(f"{path}: truncated ({len(pixels)} of {w * h} pixels)")
    return w, h, [bytearray(pixels[r * w:(r + 1) * w]) for r in range(h)]


def main():
    args = sys.argv[1:]
    if len(args) not in (2, 4):
        sys.exit(__doc__)
    res = float(args[3]) if len(args) == 4 else 0.05
    w, h, rows = read_pgm(args[0])
    width = 24
    free = [[x for x in range(w) if r[x] >= 254] for r in rows]
    best = None
    for y in range(h - width):
        band = range(y, y + width)
        if all(free[j] for j in band):
            gap = max(w - 1 - free[j][-1] for j in band) + max(free[j][0] for j in band)
            if best is None or gap < best[0]:
                best = (gap, y)
    if best is None:
        sys.exit("no band of rows has free cells on both sides")
    _, y0 = best
    band = range(y0, y0 + width)
    a = min(free[j][-1] for j in band)
    b = w + max(free[j][0] for j in band)
    joined = [bytearray(r + r) for r in rows]
    for j in band:
        for x in range(a, b + 1):
            joined[j][x] = 254
    out = pathlib.Path(args[1])
    out.mkdir(parents=True, exist_ok=True)
    (out / "joined.pgm").write_bytes(b"P5\n%d %d\n255\n" % (2 * w, h) + b"".join(joined))
    (out / "joined.yaml").write_text(
        "image: joined.pgm\n"
        f"resolution: {res}\n"
        "origin: [0.0, 0.0, 0.0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n"
    )
    print(f"{out / 'joined.yaml'}: {2 * w * res:.1f} x {h * res:.1f} m, "
          f"corridor rows {y0}..{y0 + width - 1}, columns {a}..{b}")


if __name__ == "__main__":
    main()
