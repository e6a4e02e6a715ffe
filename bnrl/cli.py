"""The ``bnrl`` command line. Every command has ``--help``; errors print one line and exit with status 2."""

from __future__ import annotations

import json
import sys
from enum import StrEnum
from pathlib import Path

import typer

from bnrl.errors import BnrlError, ConfigError

app = typer.Typer(help="bnrl: Bayesian networks and reinforcement learning workbench.",
                  no_args_is_help=True, pretty_exceptions_enable=False, add_completion=False)
data_app = typer.Typer(help="Generate, validate and summarise data tables.", no_args_is_help=True)
app.add_typer(data_app, name="data")


class Noise(StrEnum):
    gaussian = "gaussian"
    nongaussian = "nongaussian"


class OnInvalid(StrEnum):
    raise_ = "raise"
    drop = "drop"
    impute = "impute"


@data_app.command("generate")
def data_generate(
    out: Path = typer.Option(..., "--out", "-o", help="Data file to write (.csv or .parquet)."),
    d: int = typer.Option(12, "--d", help="Number of variables."),
    n: int = typer.Option(5000, "--n", help="Number of samples."),
    edge_prob: float = typer.Option(0.5, "--edge-prob", help="Bernoulli probability of each upper-triangular edge."),
    noise: Noise = typer.Option(Noise.gaussian, "--noise", help="Noise of the linear SEM (paper Sec 4.2)."),
    seed: int = typer.Option(0, "--seed", help="Random seed: same seed, same data and graph."),
    graph_out: Path | None = typer.Option(None, "--graph-out",
                                          help="Where to write the true weighted adjacency (CSV); "
                                               "default: beside the data as NAME_W.csv."),
) -> None:
    """Sample the paper's linear-SEM benchmark (Sec 4.2) and write the data and its true DAG."""
    from bnrl.data import make_benchmark
    from bnrl.io import atomic_write_frame

    ds = make_benchmark(d=d, n=n, edge_prob=edge_prob, noise=noise.value, seed=seed)
    atomic_write_frame(ds.data, out, index=False)
    stem = out.name.removesuffix(".gz").rsplit(".", 1)[0]
    graph_out = graph_out or out.with_name(f"{stem}_W.csv")
    atomic_write_frame(ds.weights, graph_out)
    typer.echo(f"wrote {out} ({n} rows x {d} columns, {noise.value} noise, seed {seed})")
    typer.echo(f"wrote {graph_out} (true DAG: {ds.dag.number_of_edges()} edges)")


@data_app.command("inspect")
def data_inspect(
    file: Path = typer.Argument(..., help="A CSV or Parquet table, one column per variable."),
    on_invalid: OnInvalid = typer.Option(OnInvalid.raise_, "--on-invalid",
                                         help="NaN/inf cells: raise (default), drop their rows, or impute column means."),
    as_json: bool = typer.Option(False, "--json", help="Print the summary as JSON."),
) -> None:
    """Validate a user's table and summarise each column (moments and a Gaussianity test)."""
    from bnrl.data import load_table, summarize

    df = load_table(file, on_invalid=on_invalid.value)
    summary = summarize(df)
    notes = {k: v for k, v in df.attrs.items() if k.startswith("bnrl_")}
    if as_json:
        typer.echo(json.dumps({"file": str(file), "rows": len(df), "columns": list(df.columns), **notes,
                               "summary": json.loads(summary.to_json(orient="index"))}, indent=2))
        return
    typer.echo(f"{file}: {len(df)} rows x {df.shape[1]} columns, all numeric and finite")
    for k, v in notes.items():
        typer.echo(f"  {k.removeprefix('bnrl_').replace('_', ' ')}: {v}")
    typer.echo(summary.to_string(float_format=lambda v: f"{v:.4g}"))


def parse_assignments(text: str | None, option: str) -> dict[str, str]:
    """``"A=a,B=b"`` as ``{"A": "a", "B": "b"}``; a malformed item raises :class:`ConfigError`."""
    out: dict[str, str] = {}
    for item in filter(None, (part.strip() for part in (text or "").split(","))):
        name, sep, state = item.partition("=")
        if not sep or not name.strip() or not state.strip():
            raise ConfigError(f"{option}: cannot read {item!r}; write NAME=STATE items separated by commas, "
                              "e.g. --evidence xray=yes,smoke=no")
        if name.strip() in out:
            raise ConfigError(f"{option}: {name.strip()!r} is given twice")
        out[name.strip()] = state.strip()
    return out


@app.command("query")
def query_cmd(
    model: Path = typer.Argument(..., help="A discrete Bayesian network as a BIF file."),
    target: list[str] = typer.Option(..., "--target", "-t", help="Query variable (repeat for a joint query)."),
    evidence: str | None = typer.Option(None, "--evidence", "-e", help="Observed states: A=a,B=b."),
    do: str | None = typer.Option(None, "--do", help="Interventions: C=c (what-if)."),
    data: Path | None = typer.Option(None, "--data", help="Discrete data (CSV/Parquet, one column per node): "
                                                          "learn the CPT posterior from it and report credible intervals."),
    samples: int = typer.Option(1000, "--samples", help="Posterior CPT draws (with --data)."),
    level: float = typer.Option(0.9, "--level", help="Credible level of the interval (with --data)."),
    ess: float = typer.Option(1.0, "--ess", help="BDeu equivalent sample size of the Dirichlet prior (with --data)."),
    seed: int = typer.Option(0, "--seed", help="Seed of the posterior draws."),
    as_json: bool = typer.Option(False, "--json", help="Print the answer as JSON."),
) -> None:
    """P(target | evidence, do(...)) on a BIF network; with --data, under the CPT posterior with intervals."""
    from bnrl.data import load_discrete_table, read_bif
    from bnrl.inference import posterior_query, query

    network = read_bif(model)
    ev, interventions = parse_assignments(evidence, "--evidence"), parse_assignments(do, "--do")
    if data is None:
        answer = query(network, target, evidence=ev, do=interventions).to_frame()
        how = "exact, on the network's own CPTs"
    else:
        from bnrl.models.cpt import CPTPosterior

        table = load_discrete_table(data)
        post = CPTPosterior(network, equivalent_sample_size=ess).fit(table, show_progress=False, seed=seed)
        answer = posterior_query(post, target, evidence=ev, do=interventions, samples=samples, level=level,
                                 seed=seed)
        how = (f"CPT posterior from {len(table)} rows of {data.name} ({post.method_}), BDeu ESS {ess}, "
               f"{samples} draws, {level:.0%} interval")
    if as_json:
        records = answer.reset_index().to_dict(orient="records")
        typer.echo(json.dumps({"targets": target, "evidence": ev, "do": interventions, "method": how,
                               "answer": records}, indent=2, default=str))
        return
    cond = ", ".join([f"{k}={v}" for k, v in ev.items()] + [f"do({k}={v})" for k, v in interventions.items()])
    typer.echo(f"P({', '.join(target)}{' | ' + cond if cond else ''})  [{how}]")
    typer.echo(answer.to_string(float_format=lambda v: f"{v:.4f}"))


@app.command("report")
def report(
    notebooks: Path = typer.Option(Path("notebooks"), "--notebooks", help="Folder of NN_name.py notebooks."),
    out: Path = typer.Option(Path("reports"), "--out", help="Folder for index.html and the pages."),
    quick: bool = typer.Option(True, "--quick/--full", help="Quick mode (BNRL_QUICK=1) shrinks every loop."),
    timeout: int = typer.Option(900, "--timeout", help="Seconds one cell may run."),
) -> None:
    """Execute every tutorial notebook and write a browsable HTML report (what `make demo` runs)."""
    from bnrl.report import build_report

    summary = build_report(notebooks, out, quick=quick, timeout=timeout)
    for line in summary.lines():
        typer.echo(line)
    typer.echo(f"open {summary.index.resolve()} in a browser")
    if not summary.ok:
        raise typer.Exit(1)


def main() -> None:
    """Console entry point: run the app, turning any :class:`BnrlError` into one line on stderr."""
    try:
        app()
    except BnrlError as err:
        typer.echo(f"error: {err}", err=True)
        sys.exit(2)


if __name__ == "__main__":
    main()
