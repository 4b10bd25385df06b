"""Whether two runs' trajectory.npz hold the same arrays, bit for bit: exit 0 if so, 1 if not.

    .venv/bin/python docker/same_trajectory.py A/trajectory.npz B/trajectory.npz LABEL

Prints one line to stderr, "LABEL identical, N arrays" or "LABEL DIFFERENT: names". The
``solver_path`` array, which records which solver path solved, is left out of the comparison
and its counts printed instead: the image holds no compiled NLPs (docker/README.md, Limits),
so its AUV solves uncompiled where the host may load generated C, with the same iterates.
"""

from __future__ import annotations

import sys

import numpy as np

from rrmpc.orchestrator.sink import solver_path_counts


def main(a_path: str, b_path: str, label: str) -> int:
    a, b = (dict(np.load(p)) for p in (a_path, b_path))
    paths = (solver_path_counts(a), solver_path_counts(b))
    a.pop("solver_path", None)
    b.pop("solver_path", None)
    diff = sorted(set(a) ^ set(b)) + [k for k in sorted(set(a) & set(b))
                                      if not np.array_equal(a[k], b[k], equal_nan=a[k].dtype.kind in "fc")]
    verdict = f"identical, {len(a)} arrays" if not diff else "DIFFERENT: " + ", ".join(diff)
    print(f"{label} {verdict} (solves per path: {paths[0]} against {paths[1]})", file=sys.stderr)
    return 1 if diff else 0


if __name__ == "__main__":
    sys.exit(main(*sys.argv[1:4]))
