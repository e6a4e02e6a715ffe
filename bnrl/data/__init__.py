"""Data for bnrl: reading and checking user tables, synthetic linear-SEM benchmarks, and shipped networks."""

from bnrl._lazy import lazy_getattr

_LAZY = {**dict.fromkeys(("ACCEPTED_EXTENSIONS", "ON_INVALID", "load_discrete_table", "load_table", "read_cells",
                           "summarize", "validate_frame"), "bnrl.data.loading"),
         **dict.fromkeys(("BENCHMARK_PARAMS", "BENCHMARK_SEEDS", "benchmark_paths", "data_dir", "list_networks",
                           "load_benchmark", "load_network", "read_bif", "sample_network", "forward_sample"),
                          "bnrl.data.repository"),
         **dict.fromkeys(("NOISE_TYPES", "SyntheticDataset", "make_benchmark", "simulate_linear_sem", "simulate_noise",
                           "simulate_weights"), "bnrl.data.synthetic")}

__all__ = [
    "ACCEPTED_EXTENSIONS",
    "BENCHMARK_PARAMS",
    "BENCHMARK_SEEDS",
    "NOISE_TYPES",
    "ON_INVALID",
    "SyntheticDataset",
    "benchmark_paths",
    "data_dir",
    "forward_sample",
    "list_networks",
    "load_benchmark",
    "load_discrete_table",
    "load_network",
    "load_table",
    "make_benchmark",
    "read_cells",
    "read_bif",
    "sample_network",
    "simulate_linear_sem",
    "simulate_noise",
    "simulate_weights",
    "summarize",
    "validate_frame",
]


__getattr__ = lazy_getattr(__name__, _LAZY)
