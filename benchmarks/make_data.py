"""Regenerate the shipped synthetic benchmark files under data/benchmark/.

Usage (from the repository root)::

    python benchmarks/make_data.py            # writes data/benchmark/
    python benchmarks/make_data.py --out DIR  # writes DIR/benchmark/ instead

For noise in {gaussian, nongaussian} and seed in 0..4 it writes ``{noise}_seed{seed}.parquet`` (the
5000 x 12 float64 samples, columns X0..X11) and ``{noise}_seed{seed}_W.csv`` (the weighted true adjacency,
node names as header and index, row = parent) from ``bnrl.data.make_benchmark(d=12, n=5000,
edge_prob=0.5, noise=noise, seed=seed)``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:  # run from a checkout without installing
    sys.path.insert(0, str(REPO))

from bnrl.data import BENCHMARK_PARAMS, BENCHMARK_SEEDS, NOISE_TYPES, benchmark_paths, make_benchmark  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--out", type=Path, default=REPO / "data", help="data folder (default: the repo's data/)"
    )
    args = parser.parse_args(argv)
    (args.out / "benchmark").mkdir(parents=True, exist_ok=True)
    for noise in NOISE_TYPES:
        for seed in BENCHMARK_SEEDS:
            ds = make_benchmark(**BENCHMARK_PARAMS, noise=noise, seed=seed)
            x_path, w_path = benchmark_paths(noise, seed, root=args.out)
            ds.data.to_parquet(x_path, index=False, engine="pyarrow", compression="zstd")
            ds.weights.to_csv(w_path, float_format="%.17g")
            print(f"{x_path.relative_to(args.out)}: {ds.data.shape}, {ds.dag.number_of_edges()} edges")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
