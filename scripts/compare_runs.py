#!/usr/bin/env python3
"""Compare two biax run files dataset by dataset, bit for bit.

    python3 scripts/compare_runs.py A/run.h5 B/run.h5 [--ignore-attr NAME ...]

Every numeric dataset of either file must exist in both with the same dtype, shape and bytes
(NaN compared as bits); every numeric attribute likewise.  What cannot be the same between two
runs is left out: wall-clock attributes (``wall_time``, ``saved``, ``created``, ``biax_version``),
the checkpoints' checksums (they cover the ``saved`` time) and the checkpoint counter in group
names (``/checkpoints/0003_seat_end`` is compared with the same stage and label in the other file),
and the mid-stage checkpoints, which are written on a wall-clock period (``--with-partial`` keeps
them).
Exit 0 when equal, 1 with one line per difference otherwise.  This is the check for refactors and
resume; physics is judged on ensembles, never with this.
"""

from __future__ import annotations

import argparse
import re
import sys

import h5py
import numpy as np

#: attributes that depend on the clock, the version or the checksum of those
CLOCK_ATTRS = {"wall_time", "saved", "created", "biax_version", "sha256"}


def _key(name: str) -> str:
    """Path with each checkpoint's counter dropped (``/checkpoints/0003_seat_end`` -> ``seat_end``)
    and a mid-stage step tag's zero padding normalised."""
    parts = name.split("/")
    if len(parts) >= 2 and parts[0] == "checkpoints":
        tag = re.sub(r"^\d+_", "", parts[1])
        tag = re.sub(r"step0*(\d+)$", r"step\1", tag)
        parts[1] = tag
    return "/".join(parts)


def _collect(f: h5py.File, with_partial: bool) -> tuple[dict, dict]:
    datasets, attrs = {}, {}

    def visit(name, obj):
        key = _key(name)
        parts = key.split("/")
        if not with_partial and parts[0] == "checkpoints" and len(parts) > 1 and not parts[1].endswith("_end"):
            return
        for a, v in obj.attrs.items():
            attrs[f"{key}@{a}"] = v
        if isinstance(obj, h5py.Dataset):
            datasets[key] = obj[()]

    for a, v in f.attrs.items():
        attrs[f"@{a}"] = v
    f.visititems(visit)
    if not with_partial:  # counts the partial checkpoints too
        attrs.pop("checkpoints@next_index", None)
    return datasets, attrs


def _same(a, b) -> bool:
    a, b = np.asarray(a), np.asarray(b)
    if a.dtype != b.dtype or a.shape != b.shape:
        return False
    if a.dtype.kind in "fciub":
        return a.tobytes() == b.tobytes()
    return bool(np.all(a == b)) if a.size else True


def compare(path_a: str, path_b: str, ignore_attrs: set[str], with_partial: bool = False) -> list[str]:
    problems = []
    with h5py.File(path_a, "r") as fa, h5py.File(path_b, "r") as fb:
        da, aa = _collect(fa, with_partial)
        db, ab = _collect(fb, with_partial)
    for key in sorted(set(da) | set(db)):
        if key not in da or key not in db:
            problems.append(f"dataset {key}: only in {'A' if key in da else 'B'}")
        elif not _same(da[key], db[key]):
            x, y = np.asarray(da[key]), np.asarray(db[key])
            detail = f"{x.dtype}{x.shape} vs {y.dtype}{y.shape}"
            if x.shape == y.shape and x.dtype.kind == "f" and y.dtype.kind == "f":
                diff = np.abs(x - y)
                detail += f", {int(np.count_nonzero(diff != 0))} values differ, largest {np.nanmax(diff):.3e}"
            problems.append(f"dataset {key}: differs ({detail})")
    skip = CLOCK_ATTRS | ignore_attrs
    for key in sorted(set(aa) | set(ab)):
        if key.rsplit("@", 1)[1] in skip:
            continue
        if key not in aa or key not in ab:
            problems.append(f"attr {key}: only in {'A' if key in aa else 'B'}")
        elif not _same(aa[key], ab[key]):
            problems.append(f"attr {key}: {aa[key]!r} vs {ab[key]!r}")
    return problems


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("a")
    ap.add_argument("b")
    ap.add_argument("--ignore-attr", action="append", default=[], help="an attribute name to leave out")
    ap.add_argument("--with-partial", action="store_true", help="compare the mid-stage checkpoints too")
    args = ap.parse_args(argv)
    problems = compare(args.a, args.b, set(args.ignore_attr), args.with_partial)
    for line in problems:
        print(line)
    print(f"{args.a} vs {args.b}: {'identical' if not problems else f'{len(problems)} differences'}")
    return 0 if not problems else 1


if __name__ == "__main__":
    sys.exit(main())
