"""Boundary F1: the vectorised metric (:class:`t4m.metrics.BoundaryF1`) against the plain point-by-point
oracle (:func:`t4m.metrics.boundary_f1_reference`).

Maps are random blobs (smoothing sigma = side / 40 cells): one smoothed noise field per label, each cell
gets the label of the highest field; the prediction adds a weaker independent smoothed field per label, so
its boundaries lie near the ground truth's (a mix of hits and misses). About 70 % of the cells are observed.

    python benchmarks/bench_bf1.py                # 250 x 250 and 1000 x 1000 maps
    python benchmarks/bench_bf1.py --sizes 250    # only the small one

Checks that both give identical counts and scores, prints a table and, last, one JSON line with
speedup = reference_time / fast_time per size. Run with OMP_NUM_THREADS=1 for single-core timings.
"""

from __future__ import annotations

import argparse
import time

import cv2
import numpy as np
import torch
from _record import add_record_options, emit  # benchmarks/_record.py, beside this script

from t4m.constants import NUM_CLASSES
from t4m.metrics import BoundaryF1, boundary_f1_reference
from t4m.metrics.boundary import COUNT_KEYS


def blob_maps(side: int, seed: int = 0, sigma: float | None = None) -> tuple[np.ndarray, ...]:
    """``(pred, target, observed)`` (side, side) maps: int64 labels in [0, 13) and a bool mask.

    One Gaussian-smoothed noise field per label; a cell takes the label whose field is highest there
    (blobs of about ``sigma`` cells, no banding). The prediction adds a weaker independent field per label.
    """
    rng = np.random.default_rng(seed)
    sigma = sigma if sigma is not None else side / 40

    def smooth_fields() -> np.ndarray:
        noise = rng.standard_normal((NUM_CLASSES, side, side)).astype(np.float32)
        return np.stack([cv2.GaussianBlur(field, (0, 0), sigma) for field in noise])

    fields = smooth_fields()
    target = fields.argmax(0).astype(np.int64)
    pred = (fields + 0.3 * smooth_fields()).argmax(0).astype(np.int64)
    observed = cv2.GaussianBlur(rng.standard_normal((side, side)).astype(np.float32), (0, 0), sigma)
    return pred, target, observed > -0.6 * observed.std()


def time_fast(pred, target, observed, repeats: int) -> tuple[float, BoundaryF1]:
    args = [torch.from_numpy(a[None]) for a in (pred, target, observed)]
    times = []
    for _ in range(repeats):
        metric = BoundaryF1()
        start = time.perf_counter()
        metric.update(*args)
        metric.compute()
        times.append(time.perf_counter() - start)
    return min(times), metric


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--sizes", type=int, nargs="+", default=[250, 1000], help="map sides (cells)")
    parser.add_argument("--repeats", type=int, default=5, help="runs of the fast metric (the best counts)")
    parser.add_argument("--seed", type=int, default=0)
    add_record_options(parser)
    args = parser.parse_args()

    rows, speedups = [], {}
    for side in args.sizes:
        pred, target, observed = blob_maps(side, args.seed)
        fast_s, metric = time_fast(pred, target, observed, args.repeats)
        start = time.perf_counter()
        ref = boundary_f1_reference([pred], [target], [observed])
        ref_s = time.perf_counter() - start
        counts = np.stack([getattr(metric, key).numpy() for key in COUNT_KEYS])
        out = metric.compute()
        equal = bool(
            (counts == ref["counts"]).all()
            and np.array_equal(out["bf1"].numpy(), ref["bf1"], equal_nan=True)
            and out["mbf1"].item() == ref["mbf1"]
        )
        if not equal:
            raise SystemExit(f"{side} x {side}: the vectorised metric disagrees with the reference")
        points = int(ref["counts"][1].sum() + ref["counts"][3].sum())
        speedups[f"{side}x{side}"] = round(ref_s / fast_s, 1)
        rows.append((f"{side} x {side}", points, ref_s, fast_s, ref_s / fast_s, ref["mbf1"], equal))

    header = ("map", "boundary points", "reference s", "vectorised s", "speedup", "mBF1", "equal")
    print("| " + " | ".join(header) + " |")
    print("|" + "|".join("---" for _ in header) + "|")
    for name, points, ref_s, fast_s, speedup, mbf1, equal in rows:
        print(f"| {name} | {points} | {ref_s:.3f} | {fast_s:.4f} | {speedup:.0f}x | {mbf1:.4f} | {equal} |")
    keys = [f"{side}x{side}" for side in args.sizes]
    figures = {
        "boundary_points": {key: row[1] for key, row in zip(keys, rows, strict=True)},
        "reference_seconds": {key: round(row[2], 4) for key, row in zip(keys, rows, strict=True)},
        "vectorised_seconds": {key: round(row[3], 5) for key, row in zip(keys, rows, strict=True)},
        "speedup": speedups,
        "mbf1": {key: round(row[5], 4) for key, row in zip(keys, rows, strict=True)},
    }
    emit("bench_bf1", {**figures, "threads": torch.get_num_threads(), "fast_repeats": args.repeats}, args)


if __name__ == "__main__":
    main()
