"""Where colours are in a screenshot (tests/viewer.rs).

For each --match (`green`, `red`: pixels of that hue, at whatever shade the
viewer draws them, e.g. a lane at ~80 % over its dark background; or
`rgb:R,G,B`: pixels within --tolerance, L1 in RGB): how many pixels match,
and their bands: runs of consecutive rows that each hold a
horizontal run of at least --min-run such pixels, at least --min-height rows
tall (a state-timeline lane is such a band, 1/36 of the window's height;
text, markers and lines are not). Prints one JSON object:
{"width", "height", "counts": [...], "bands": [[[y0, y1, x0, x1], ...], ...]}
"""

import argparse
import json

import numpy as np
from PIL import Image


def bands_of(mask, min_run, min_height):
    rows = []
    for y in range(mask.shape[0]):
        m = np.concatenate(([False], mask[y], [False])).astype(np.int8)
        d = np.diff(m)
        starts = np.flatnonzero(d == 1)
        ends = np.flatnonzero(d == -1)
        if len(starts) == 0:
            rows.append(None)
            continue
        k = int(np.argmax(ends - starts))
        rows.append((int(starts[k]), int(ends[k])) if ends[k] - starts[k] >= min_run else None)
    out = []
    y = 0
    while y < len(rows):
        if rows[y] is None:
            y += 1
            continue
        y0 = y
        x0, x1 = rows[y]
        while y < len(rows) and rows[y] is not None:
            x0, x1 = min(x0, rows[y][0]), max(x1, rows[y][1])
            y += 1
        if y - y0 >= min_height:
            out.append([y0, y, x0, x1])
    return out


def main():
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--file", required=True)
    p.add_argument("--match", action="append", default=[], help="green, red, grey or rgb:R,G,B")
    p.add_argument("--tolerance", type=int, default=40)
    p.add_argument("--min-run", type=int, default=150)
    p.add_argument("--min-height", type=int, help="rows (default: the image height / 60)")
    a = p.parse_args()
    img = np.asarray(Image.open(a.file).convert("RGB"), dtype=np.int16)
    min_height = a.min_height or img.shape[0] // 60
    counts, bands = [], []
    r, g, b = img[:, :, 0], img[:, :, 1], img[:, :, 2]
    for spec in a.match:
        if spec == "green":
            # Green dominates: not cyan, not grey, not the ramp palette.
            mask = (g >= 70) & (g > 2 * r) & (g > 2 * b)
        elif spec == "red":
            # Red dominates: not orange (r = 2 g), not a dark purple-red.
            mask = (r >= 100) & (r > 2.5 * g) & (r > 2.5 * b)
        elif spec == "grey":
            # Neutral mid grey, at whatever shade (not the dark background,
            # not white text).
            mask = (np.abs(r - g) <= 8) & (np.abs(g - b) <= 8) & (g >= 90) & (g <= 175)
        elif spec.startswith("rgb:"):
            c = np.array([int(v) for v in spec[4:].split(",")], dtype=np.int16)
            mask = np.abs(img - c).sum(axis=2) <= a.tolerance
        else:
            p.error(f"--match {spec!r}: want green, red, grey or rgb:R,G,B")
        counts.append(int(mask.sum()))
        bands.append(bands_of(mask, a.min_run, min_height))
    print(json.dumps({"width": img.shape[1], "height": img.shape[0], "counts": counts, "bands": bands}))


if __name__ == "__main__":
    main()
