#!/usr/bin/env python3
"""Nearest-neighbour search side by side with the anchors, on the same vectors and queries.

The project's exact search and its graph backends (`--backends`: hnsw-rs, hnsw-rs-packed, packed,
usearch; `imaginarium bench hnsw`, which writes its synthetic set as .npy), against NumPy's matrix-vector product and hnswlib (installed
from PyPI when missing), with the same graph parameters. Queries run one at a time on one thread on
both sides; builds use every core.

    cargo build --release -p imaginarium-services
    python3 tests/scripts/ann_side_by_side.py --bin target/release/imaginarium --n 100000 --queries 100 [--rounds 3]

Prints build times, exact-search rates and, per ef, recall@10 (against NumPy's exact answer) and
queries/s for each backend and hnswlib, with the ratios and the speed-up over exact search. Exact
search is timed in turns (`imaginarium bench exact` on the exported files, then NumPy, round after
round): this machine's memory bandwidth drifts by 2× from minute to minute, and a scan that reads
150 MB a query follows it.
"""

import argparse
import os
import re
import subprocess
import tempfile
import time

# One thread for NumPy's BLAS, as the project's queries run on one thread.
for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[var] = "1"

import numpy as np  # noqa: E402

from pip_import import ensure  # noqa: E402


def run_project(args, out):
    cmd = [
        args.bin, "bench", "hnsw", "--n", str(args.n), "--queries", str(args.queries),
        "--max-connections", str(args.m), "--ef-construction", str(args.ef_construction),
        "--backends", args.backends, "--export", out,
    ]
    text = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
    print(text, end="")
    exact = float(re.search(r"exact search: ([\d.]+) queries/s \(one query", text).group(1))
    batch = float(re.search(r"in one batch: ([\d.]+) queries/s", text).group(1))
    # One block per backend: its build line, then a row per ef.
    backends = {}
    for block in re.finditer(r"^  (\S+) build: .* in ([\d.]+) s.*\n.*\n((?:\s+\d+\s+[\d.]+\s+[\d.]+\s+[\d.]+×[^\n]*\n?)+)",
                             text, re.M):
        curve = {
            int(m.group(1)): (float(m.group(2)), float(m.group(3)))
            for m in re.finditer(r"^\s+(\d+)\s+([\d.]+)\s+([\d.]+)\s+[\d.]+×", block.group(3), re.M)
        }
        backends[block.group(1)] = (float(block.group(2)), curve)
    return exact, batch, backends


def exact_top10(vectors, q, product=np.matmul):
    scores = product(vectors, q)
    top = np.argpartition(-scores, 10)[:10]
    return set(top[np.argsort(-scores[top])].tolist())


def alternate_exact(args, out, vectors, queries):
    """Exact search, the project's (`bench exact` on the exported files) and NumPy's, in turns:
    the machine's memory bandwidth drifts from minute to minute, so each round times both sides
    back to back and the ratio is the median of the rounds' ratios."""
    rates = {"ours_one": [], "ours_batch": [], "numpy_one": [], "einsum_one": [], "numpy_batch": []}
    # NumPy's own SIMD loop, which on some machines outruns its BLAS's matrix-vector product.
    einsum = lambda m, q: np.einsum("ij,j->i", m, q)  # noqa: E731
    cmd = [args.bin, "bench", "exact", "--vectors", os.path.join(out, "vectors.npy"),
           "--queries", os.path.join(out, "queries.npy"), "--rounds", "1"]
    for _ in range(args.exact_rounds):
        text = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
        m = re.search(r"one at a time ([\d.]+) queries/s, one batch ([\d.]+) queries/s", text)
        rates["ours_one"].append(float(m.group(1)))
        rates["ours_batch"].append(float(m.group(2)))
        t = time.perf_counter()
        for q in queries:
            exact_top10(vectors, q)
        rates["numpy_one"].append(len(queries) / (time.perf_counter() - t))
        t = time.perf_counter()
        for q in queries:
            exact_top10(vectors, q, einsum)
        rates["einsum_one"].append(len(queries) / (time.perf_counter() - t))
        t = time.perf_counter()
        _ = vectors @ queries.T
        rates["numpy_batch"].append(len(queries) / (time.perf_counter() - t))
    result = {k: float(np.median(v)) for k, v in rates.items()}
    # One query at a time against the faster of NumPy's two ways in each round.
    best_numpy = np.maximum(rates["numpy_one"], rates["einsum_one"])
    for mode, theirs in (("one", best_numpy), ("batch", np.array(rates["numpy_batch"]))):
        ratios = np.array(rates[f"ours_{mode}"]) / theirs
        result[f"ratio_{mode}"] = float(np.median(ratios))
        result[f"ratios_{mode}"] = ", ".join(f"{r:.2f}" for r in ratios)
    return result


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--bin", default="target/release/imaginarium")
    p.add_argument("--n", type=int, default=100_000)
    p.add_argument("--queries", type=int, default=100)
    p.add_argument("--m", type=int, default=16)
    p.add_argument("--ef-construction", type=int, default=100)
    p.add_argument("--backends", default="hnsw-rs,usearch", help="the project's graph backends to run")
    p.add_argument("--rounds", type=int, default=1,
                   help="rounds of graph builds and queries, the project's and hnswlib's back to back")
    p.add_argument("--exact-rounds", type=int, default=7,
                   help="rounds of exact search, the project's and NumPy's in turn")
    args = p.parse_args()
    hnswlib = ensure("hnswlib")

    # Each round builds every graph anew, the project's and hnswlib's, and times them back to back:
    # the machine drifts from minute to minute more than the sides differ, and graphs built in
    # parallel differ from build to build. Each ratio is taken within its round.
    rounds = []
    with tempfile.TemporaryDirectory() as out:
        for r in range(args.rounds):
            _, _, backends = run_project(args, out)
            if r == 0:
                # The synthetic set is seeded: every round exports the same vectors and queries.
                vectors = np.load(os.path.join(out, "vectors.npy"))
                queries = np.load(os.path.join(out, "queries.npy"))
                truth = [exact_top10(vectors, q) for q in queries]
                exact = alternate_exact(args, out, vectors, queries)
            efs = sorted({ef for _, curve in backends.values() for ef in curve})
            theirs, hnswlib_build = run_hnswlib(hnswlib, args, vectors, queries, truth, efs)
            rounds.append((backends, theirs, hnswlib_build))
    exact_qps = exact["ours_one"]
    med = lambda xs: float(np.median(xs))  # noqa: E731

    print(f"\nside by side: {len(vectors)} × {vectors.shape[1]} vectors, {len(queries)} queries, "
          f"M = {args.m}, ef_construction = {args.ef_construction}, {args.rounds} round(s) (medians)")
    print(f"exact, one query at a time ({args.exact_rounds} rounds in turn, medians): "
          f"imaginarium {exact['ours_one']:.1f} q/s, numpy {exact['numpy_one']:.1f} q/s (BLAS sgemv), "
          f"{exact['einsum_one']:.1f} q/s (einsum); ratio to the faster {exact['ratio_one']:.2f}× "
          f"(rounds: {exact['ratios_one']})")
    print(f"exact, one batch: imaginarium {exact['ours_batch']:.1f} q/s, numpy {exact['numpy_batch']:.1f} q/s; "
          f"ratio {exact['ratio_batch']:.2f}× (rounds: {exact['ratios_batch']})")
    hnswlib_build = med([h for _, _, h in rounds])
    for name in rounds[0][0]:
        builds = [b[name][0] for b, _, _ in rounds]
        build_ratios = ", ".join(f"{b[name][0] / h:.2f}" for b, _, h in rounds)
        print(f"\n{name}: build {med(builds):.1f} s, hnswlib {hnswlib_build:.1f} s "
              f"({med([b[name][0] / h for b, _, h in rounds]):.2f}×; rounds: {build_ratios})")
        print(f"{'ef':>5} {'recall (ours)':>14} {'q/s (ours)':>11} {'recall (hnswlib)':>17} "
              f"{'q/s (hnswlib)':>14} {'q/s ratio':>10} {'× exact':>8}  ratio per round")
        for ef in sorted(rounds[0][0][name][1]):
            ours = [b[name][1][ef] for b, _, _ in rounds]
            hers = [t[ef] for _, t, _ in rounds]
            ratios = [o[1] / h[1] for o, h in zip(ours, hers)]
            q = med([o[1] for o in ours])
            print(f"{ef:>5} {med([o[0] for o in ours]):>14.4f} {q:>11.0f} {med([h[0] for h in hers]):>17.4f} "
                  f"{med([h[1] for h in hers]):>14.0f} {med(ratios):>9.2f}× {q / exact_qps:>7.0f}×  "
                  + ", ".join(f"{x:.2f}" for x in ratios))


def run_hnswlib(hnswlib, args, vectors, queries, truth, efs):
    """hnswlib's graph over the same vectors (built with every core), then recall@10 and queries/s
    per ef, one query at a time on one thread."""
    index = hnswlib.Index(space="l2", dim=vectors.shape[1])
    t = time.perf_counter()
    index.init_index(max_elements=len(vectors), ef_construction=args.ef_construction, M=args.m)
    index.add_items(vectors, np.arange(len(vectors)), num_threads=os.cpu_count())
    build = time.perf_counter() - t
    index.set_num_threads(1)
    theirs = {}
    for ef in efs:
        index.set_ef(ef)
        t = time.perf_counter()
        found = [index.knn_query(q.reshape(1, -1), k=10)[0][0] for q in queries]
        qps = len(queries) / (time.perf_counter() - t)
        recall = np.mean([len(truth[i] & set(f.tolist())) / 10 for i, f in enumerate(found)])
        theirs[ef] = (recall, qps)
    return theirs, build

if __name__ == "__main__":
    main()
