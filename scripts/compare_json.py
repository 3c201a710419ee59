"""Compare every number of two JSON files to a relative tolerance (a numbers-unchanged check).

Usage: ``python scripts/compare_json.py A.json B.json [RTOL] [MAX_LINES]`` (default ``1e-8``, 60).
Prints the count and one line per difference: a number further apart than ``RTOL`` relative, a
key present in one file only, a list of another length, or any other value that differs. Two
NaNs agree. Exit status 1 when anything differs.
"""

from __future__ import annotations

import json
import math
import sys


def differences(a, b, rtol: float, path: str = "") -> list[str]:
    if isinstance(a, dict) and isinstance(b, dict):
        out = []
        for k in sorted(set(a) | set(b)):
            if k not in a or k not in b:
                out.append(f"{path}/{k}: only in {'A' if k in a else 'B'}")
            else:
                out += differences(a[k], b[k], rtol, f"{path}/{k}")
        return out
    if isinstance(a, list) and isinstance(b, list):
        out = [f"{path}: length {len(a)} vs {len(b)}"] if len(a) != len(b) else []
        for i, (u, v) in enumerate(zip(a, b, strict=False)):
            out += differences(u, v, rtol, f"{path}/{i}")
        return out
    numbers = (int, float)
    if isinstance(a, numbers) and isinstance(b, numbers) and not isinstance(a, bool):
        if a == b or (math.isnan(a) and math.isnan(b)):
            return []
        return [] if abs(a - b) <= rtol * max(abs(a), abs(b)) else [f"{path}: {a!r} vs {b!r}"]
    return [] if a == b else [f"{path}: {a!r} vs {b!r}"]


def main(argv: list[str]) -> int:
    with open(argv[0]) as fa, open(argv[1]) as fb:
        a, b = json.load(fa), json.load(fb)
    rtol = float(argv[2]) if len(argv) > 2 else 1e-8
    most = int(argv[3]) if len(argv) > 3 else 60
    found = differences(a, b, rtol)
    print(f"{len(found)} differences")
    for line in found[:most]:
        print(" ", line)
    return 1 if found else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
