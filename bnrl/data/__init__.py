"""Data for bnrl: reading and checking user tables, synthetic linear-SEM benchmarks, and shipped networks."""

from bnrl.data.loading import (
    ACCEPTED_EXTENSIONS,
    ON_INVALID,
    load_discrete_table,
    load_table,
    summarize,
    validate_frame,
)
from bnrl.data.repository import (
    BENCHMARK_PARAMS,
    BENCHMARK_SEEDS,
    benchmark_paths,
    data_dir,
    list_networks,
    load_benchmark,
    load_network,
    read_bif,
    sample_network,
)
from bnrl.data.synthetic import (
    NOISE_TYPES,
    SyntheticDataset,
    make_benchmark,
    simulate_linear_sem,
    simulate_noise,
    simulate_weights,
)

__all__ = [
    "ACCEPTED_EXTENSIONS",
    "BENCHMARK_PARAMS",
    "BENCHMARK_SEEDS",
    "NOISE_TYPES",
    "ON_INVALID",
    "SyntheticDataset",
    "benchmark_paths",
    "data_dir",
    "list_networks",
    "load_benchmark",
    "load_discrete_table",
    "load_network",
    "load_table",
    "make_benchmark",
    "read_bif",
    "sample_network",
    "simulate_linear_sem",
    "simulate_noise",
    "simulate_weights",
    "summarize",
    "validate_frame",
]
