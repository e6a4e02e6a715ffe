"""The ``bnrl`` command line. Every command has ``--help``; errors print one line and exit with status 2."""

from __future__ import annotations

import json
import sys
import warnings
from enum import StrEnum
from pathlib import Path

import typer

from bnrl.checks import check_choice, check_names
from bnrl.data import load_discrete_table, load_table, make_benchmark, read_bif, summarize
from bnrl.data.discrete import load_typed_table, summarize_states
from bnrl.errors import BnrlError, BnrlWarning, ConfigError, NonNumericColumnError
from bnrl.experiments import beliefs as beliefs_grid
from bnrl.experiments import control as control_grid
from bnrl.experiments import marl as marl_grid
from bnrl.experiments import marl_transfer as transfer_grid
from bnrl.experiments.grid import bench_options
from bnrl.experiments.shipped import ship_marl, ship_structure, write_shipped
from bnrl.graphs import check_dag, is_dag, read_graph, structure_metrics, write_graph
from bnrl.io import atomic_write_frame
from bnrl.models.dirichlet import DEFAULT_UNSEEN, FIT_UNSEEN, UNSEEN_ROWS
from bnrl.models.em import MISSING_METHODS
from bnrl.models.posterior_file import sidecar_path
from bnrl.report import build_report
from bnrl.scores.linear import BICScore
from bnrl.views.belief import BeliefState, read_query_file
from bnrl.views.server import bind, serve
from bnrl.whatif import (
    _check_kind,
    average_model,
    bootstrap_variance,
    fit_model,
    model_kind,
    parse_assignments,
    query_batch,
    query_model,
    read_regime_table,
    save_model,
)

app = typer.Typer(help="bnrl: Bayesian networks and reinforcement learning workbench.",
                  no_args_is_help=True, pretty_exceptions_enable=False, add_completion=False)
data_app = typer.Typer(help="Generate, validate and summarise data tables.", no_args_is_help=True)
app.add_typer(data_app, name="data")
bench_app = typer.Typer(help="Benchmarks that reproduce the paper's figures.", no_args_is_help=True)
app.add_typer(bench_app, name="bench")


NA_HELP = ("Tokens, besides an empty cell, that mark a missing cell (comma-separated, e.g. NA,?). By "
           "default every other cell is a value as written: TRUE, None, NA and 01 are states.")
MISSING_HELP = ("Discrete table with missing cells: how the CPTs are fitted. em (default): EM over the missing "
                "cells, valid when they are missing at random; available: each CPT from the rows observing its "
                "family, valid only when missing completely at random; impute: multiple imputation by data "
                "augmentation, one completed table per bootstrap DAG (structure-averaged models only); svi: "
                "Pyro SVI over the enumerated cells (slow).")
MISSING_STRUCTURE_HELP = ("Discrete table with missing cells: how the DAGs are learnt. sem (default): structural EM "
                          "(the learner on tables completed by draws from the EM fit, the DAG of best observed-data "
                          "BIC kept) and the bootstrap on resamples completed the same way; available: each family "
                          "scored on the rows observing it, valid only when cells are missing completely at random.")


def _missing_options(kind: str, missing: str | None, missing_structure: str | None,
                     averaged: bool) -> tuple[str, str | None]:
    """``(missing_method, missing_structure)`` of ``--missing`` / ``--missing-structure``, checked."""
    from bnrl.structure.discrete_missing import MISSING_STRUCTURES  # deferred: loads scipy, torch

    if kind != "discrete" and (missing is not None or missing_structure is not None):
        raise ConfigError("--missing and --missing-structure apply to discrete tables; a continuous table's holes "
                          "are fitted by Gaussian EM: drop them")
    if missing is not None:
        check_choice("--missing", missing, (*MISSING_METHODS, "impute"))
    if missing == "impute" and not averaged:
        raise ConfigError("--missing impute draws one completed table per bootstrap DAG of a structure-averaged "
                          "model; on one DAG (bnrl fit, --fixed-structure) use --missing em or available")
    if missing_structure is not None:
        check_choice("--missing-structure", missing_structure, MISSING_STRUCTURES)
    return missing or "em", missing_structure


class Noise(StrEnum):
    gaussian = "gaussian"
    nongaussian = "nongaussian"


class DataType(StrEnum):
    auto = "auto"
    discrete = "discrete"
    continuous = "continuous"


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
    na_values: str | None = typer.Option(None, "--na-values", help=NA_HELP),
    data_type: DataType = typer.Option(DataType.continuous, "--data-type", help="continuous (default: every "
                                       "column numeric, moments), discrete (states as written, counted) or auto."),
    max_states: int = typer.Option(50, "--max-states", help="Most states a discrete column may have."),
    as_json: bool = typer.Option(False, "--json", help="Print the summary as JSON."),
) -> None:
    """Validate a user's table and summarise each column (moments and a Gaussianity test; for a discrete table
    its states as the table spells them)."""
    if data_type != DataType.continuous:
        kind, table = load_typed_table(file, data_type.value, max_states, na_values=na_values)
        if kind == "discrete":
            summary = summarize_states(table)
            if as_json:
                typer.echo(json.dumps({"file": str(file), "rows": len(table.codes), "columns": table.columns,
                                       "data_type": kind, "summary": json.loads(summary.to_json(orient="index"))},
                                      indent=2, default=str))
                return
            typer.echo(f"{file}: {len(table.codes)} rows x {len(table.columns)} columns, discrete (states as written)")
            typer.echo(summary.to_string(float_format=lambda v: f"{v:.3g}"))
            return

    try:
        df = load_table(file, on_invalid=on_invalid.value, na_values=na_values)
    except NonNumericColumnError as err:
        raise NonNumericColumnError(f"{err} A table of states (discrete) is summarised with --data-type auto "
                                    "or --data-type discrete.") from None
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


def _choices(text: str, allowed, what: str) -> list[str]:
    """Comma-separated names, each one of ``allowed``, else :class:`ConfigError` listing them."""
    names = [x.strip() for x in text.split(",") if x.strip()]
    return check_names(f"{what}(s)", names, allowed) if names else names


def _command_line(ctx: typer.Context) -> str:
    """The running command with every option's effective value, defaults included (recorded beside shipped
    results, so the run can be repeated exactly)."""
    import shlex

    import click

    words = ["bnrl", *ctx.command_path.split()[1:]]
    params = sorted(ctx.command.params, key=lambda p: not isinstance(p, click.Argument))  # declared order
    for param in params:
        value = ctx.params.get(param.name)
        if isinstance(param, click.Argument):
            words += [shlex.quote(str(value))]
            continue
        flag = max(param.opts, key=len)
        if isinstance(value, bool):
            words += [flag] if value else [max(param.secondary_opts, key=len)] if param.secondary_opts else []
        elif value is not None:
            words += [flag, shlex.quote(str(value))]  # '' stays visible: `--transfer ''`
    return " ".join(words)


def _integers(text: str, option: str) -> list[int]:
    """Comma-separated integers, else :class:`ConfigError` naming the option."""
    try:
        return [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise ConfigError(f"{option} must be comma-separated integers, got {text!r}") from None


@app.command("query")
def query_cmd(
    model: Path = typer.Argument(..., help="A model file: a discrete network (.bif, e.g. from `bnrl learn "
                                           "--out model.bif`) or a linear-Gaussian one (.json, `--model m.json`)."),
    target: list[str] | None = typer.Option(None, "--target", "-t", help="Query variable (repeat for a joint "
                                            "query); or --batch."),
    evidence: str | None = typer.Option(None, "--evidence", "-e", help="Observed states (or values): A=a,B=b, "
                                        "spelt as in the table."),
    do: str | None = typer.Option(None, "--do", help="Interventions: C=c (what-if)."),
    batch: Path | None = typer.Option(None, "--batch", help="A CSV of queries, one per row: columns target (a "
                                      "variable, or several separated by commas), evidence and do (A=a,B=b; "
                                      "empty for none). Answers them all in one run, as CSV (or --json)."),
    data: Path | None = typer.Option(None, "--data", help="A table (CSV/Parquet, one column per node): fit the "
                                     "parameter posterior on the model's graph from it (a model written by "
                                     "`bnrl learn`/`bnrl fit` holds its posterior already: model.posterior.json "
                                     "beside the .bif, or the .json model itself)."),
    na_values: str | None = typer.Option(None, "--na-values", help=NA_HELP),
    samples: int = typer.Option(1000, "--samples", help="Posterior parameter draws."),
    level: float = typer.Option(0.9, "--level", help="Credible level of the interval."),
    ess: float = typer.Option(1.0, "--ess", help="BDeu equivalent sample size of the Dirichlet prior (.bif with --data)."),
    threshold: float | None = typer.Option(None, "--threshold", help="Linear-Gaussian models: report "
                                           "P(target > THRESHOLD) instead of E[target]."),
    seed: int = typer.Option(0, "--seed", help="Seed of the posterior draws."),
    fixed_structure: bool = typer.Option(False, "--fixed-structure", help="A structure-averaged model (the "
                                         "default of `bnrl learn`, .bif or .json): answer on its one learnt "
                                         "DAG instead of pooling the bootstrap's DAGs."),
    as_json: bool = typer.Option(False, "--json", help="Print the answer as JSON."),
    query_file: Path | None = typer.Option(None, "--query", help="A JSON query, as the belief view exports it "
                                           "(`bnrl serve`): targets, evidence, do, samples, level, seed; each "
                                           "target answered on its own, as --batch does."),
) -> None:
    """P(target | evidence, do(...)) on a .bif network (with its stored posterior or --data: with credible
    intervals), or the mean E(target | evidence, do(...)) on a linear-Gaussian .json model, with point, mean, sd,
    lower, upper."""
    kind = model_kind(model)
    table = None
    if data is not None:
        table = load_discrete_table(data, na_values=na_values) if kind == "discrete" else \
            _continuous_table(data, na_values)
    options = dict(data=table, samples=samples, level=level, equivalent_sample_size=ess, threshold=threshold,
                   seed=seed, structure="fixed" if fixed_structure else None)
    if query_file is not None:
        if target or evidence or do or batch:
            raise ConfigError("--query takes the targets, evidence and interventions from the file; drop --target, "
                              "--evidence, --do and --batch")
        queries, options = read_query_file(query_file, options)
        answers = query_batch(model, queries, **options)
        typer.echo(answers.to_json(orient="records", indent=2) if as_json else
                   answers.to_csv(index=False, float_format="%.6g"), nl=not as_json)
        return
    if batch is not None:
        if target or evidence or do:
            raise ConfigError("--batch takes its targets, evidence and interventions from the file; drop "
                              "--target, --evidence and --do")

        answers = query_batch(model, load_discrete_table(batch), **options)
        typer.echo(answers.to_json(orient="records", indent=2) if as_json else
                   answers.to_csv(index=False, float_format="%.6g"), nl=not as_json)
        return
    if not target:
        raise ConfigError("name the query's target with --target/-t (or pass a file of queries with --batch)")
    ev, interventions = parse_assignments(evidence, "--evidence"), parse_assignments(do, "--do")
    answer, how = query_model(model, target, evidence=ev, do=interventions, **options)
    if data is not None and kind == "discrete":
        how = how.replace(" rows ", f" rows of {data.name} ", 1)
    if as_json:
        records = answer.reset_index().to_dict(orient="records")
        typer.echo(json.dumps({"targets": target, "evidence": ev, "do": interventions, "method": how,
                               "answer": records}, indent=2, default=str))
        return
    cond = ", ".join([f"{k}={v}" for k, v in ev.items()] + [f"do({k}={v})" for k, v in interventions.items()])
    head = "P" if kind == "discrete" else ("P" if threshold is not None else "E")
    typer.echo(f"{head}({', '.join(target)}{' | ' + cond if cond else ''})  [{how}]")
    typer.echo(answer.to_string(float_format=lambda v: f"{v:.4f}"))


@app.command("serve")
def serve_cmd(
    model: Path = typer.Argument(..., help="A model file: .bif (with its stored posterior model.posterior.json "
                                           "beside it, else its CPTs alone) or a linear-Gaussian .json."),
    port: int = typer.Option(8765, "--port", help="Port on 127.0.0.1 (0: a free one)."),
    samples: int = typer.Option(1000, "--samples", help="Posterior parameter draws (as `bnrl query`)."),
    level: float = typer.Option(0.9, "--level", help="Credible level of the intervals."),
    seed: int = typer.Option(0, "--seed", help="Seed of the posterior draws."),
) -> None:
    """The belief view of a model as a local web page: every node's posterior with its interval; a click on a
    state sets evidence, a shift-click do(). Binds 127.0.0.1 and prints a URL with a fresh token."""

    bind(port).close() if port else None  # a port in use fails before the model loads
    serve(BeliefState(model, samples=samples, level=level, seed=seed), port=port,
          echo=lambda line: typer.echo(line) or sys.stdout.flush())


def _continuous_table(path: Path, na_values: str | None = None):
    """A table for a linear-Gaussian model: continuous (empty cells kept as missing), else one line saying that
    it is discrete."""
    kind, table = load_typed_table(path, "continuous", na_values=na_values, allow_missing=True)
    return table


def _patience(value: str | None):
    """``--patience``: None (the default), ``"off"``, or an integer (validated by RLSSConfig)."""
    if value is None or value.strip().lower() == "off":
        return None if value is None else "off"
    try:
        return int(value)
    except ValueError:
        raise ConfigError(f"--patience must be a positive integer or 'off', got {value!r}") from None


@app.command("learn")
def learn_cmd(
    data: Path = typer.Argument(..., help="A table (CSV/Parquet), one column per variable: numbers (continuous) "
                                          "or states (discrete: text, or integers with at most --max-states values)."),
    method: str | None = typer.Option(None, "--method", "-m", help="Continuous (default auto: the exact optimum "
                                      "where a linear model holds at d <= 12, else robust, the rank learner; it "
                                      "prints its choice): auto, robust, rlss, rlss_p, "
                                      "rlss_hc, rlss_cp, pc, ges, hc, k2, notears, dagma, icalingam, directlingam, "
                                      "exact, obs, or the nonlinear peers dagma_mlp and pc_kci. Discrete (default tabu_obs): tabu_obs, obs, hc, tabu, exact, "
                                      "rlss, rlss_p, pc or pgmpy_hc."),
    seed: int = typer.Option(0, "--seed", help="Random seed."),
    out: Path | None = typer.Option(None, "--out", "-o", help="Write the graph: .json (node-link) or .csv "
                                    "(adjacency); for discrete data also .bif: the DAG with its posterior-mean CPTs."),
    model_out: Path | None = typer.Option(None, "--model", help="Also fit the parameter posterior on the learnt "
                                          "DAG and write it: .bif (discrete data) or .json (linear-Gaussian, "
                                          "continuous data). Query it with `bnrl query`."),
    true: Path | None = typer.Option(None, "--true", help="The true DAG (.json, .csv or .bif): adds SHD, TPR, FDR."),
    data_type: DataType = typer.Option(DataType.auto, "--data-type", help="auto (by the columns), discrete or "
                                       "continuous."),
    max_states: int = typer.Option(50, "--max-states", help="Most states a discrete column may have."),
    na_values: str | None = typer.Option(None, "--na-values", help=NA_HELP),
    score: str | None = typer.Option(None, "--score", help="Continuous, RLSS methods: nongauss (default; eq. 11 where "
                                     "residuals look Gaussian), bic (eq. 11), bic_equal or grss; RLSS, obs or exact: additive or additive_cv "
                                     "(nonlinear mechanisms). Discrete, every score-based method: bic (default) or "
                                     "bdeu."),
    ess: float = typer.Option(1.0, "--ess", help="Discrete: the BDeu equivalent sample size (score and CPT prior)."),
    iterations: int | None = typer.Option(None, "--iterations", help="RLSS iterations (default: the config's)."),
    time_budget: float | None = typer.Option(None, "--time-budget", help="Wall-time budget in seconds: RLSS, or "
                                             "the auto / robust learner's resampling (default 40)."),
    regime_column: str | None = typer.Option(None, "--regime-column", help="Continuous: a column naming each row's "
                                             "regime (condition, batch, intervention). The auto / robust learner "
                                             "adds one context variable per regime (Joint Causal Inference: "
                                             "exogenous, no arcs into them), learns on the augmented table, drops "
                                             "the context nodes and reports their arcs as each regime's targets."),
    arcs_out: Path | None = typer.Option(None, "--arcs", help="auto / robust learner: write every arc's bootstrap "
                                         "strength and direction share (CSV), the unstable ones included."),
    patience: str | None = typer.Option(None, "--patience", help="RLSS early stopping: iterations without a better "
                                        "DAG before the search stops (default 500), or 'off' to run all "
                                        "--iterations (the paper: --iterations 20000 --patience off)."),
    checkpoint: Path | None = typer.Option(None, "--checkpoint", help="RLSS checkpoint file: resumes if it exists."),
    progress: bool | None = typer.Option(None, "--progress/--no-progress", help="Show a progress bar "
                                         "(default: when stderr is a terminal)."),
    fixed_structure: bool = typer.Option(False, "--fixed-structure", help="The model's intervals on the one "
                                         "learnt DAG. Default: averaged over the DAGs of a bootstrap "
                                         "(--bootstraps resamples; on each, hill climbing for a discrete table, "
                                         "the order search under the Gaussian BIC for a continuous one), with "
                                         "each arc's strength and direction stored in the model."),
    bootstraps: int | None = typer.Option(None, "--bootstraps", help="Resamples of the structure bootstrap "
                                          "(default 50)."),
    bootstrap_method: str | None = typer.Option(None, "--bootstrap-method", help="The learner on each resample "
                                                "(discrete default hc; tabu, tabu_obs, obs, ... slower; continuous "
                                                "default obs; any DAG learner of --method)."),
    jobs: int | None = typer.Option(None, "--jobs", help="Continuous: worker processes of the structure "
                                    "bootstrap (default: every core from 16 columns up; the same DAGs for any "
                                    "number)."),
    missing: str | None = typer.Option(None, "--missing", help=MISSING_HELP),
    missing_structure: str | None = typer.Option(None, "--missing-structure", help=MISSING_STRUCTURE_HELP),
    as_json: bool = typer.Option(False, "--json", help="Print the result as JSON."),
) -> None:
    """Learn a DAG (or CPDAG for pc/ges) from data and report its score, edges and time; optionally save the
    fitted network (--out model.bif for discrete data, --model model.json for continuous data). The model's
    intervals are averaged over the DAGs of a bootstrap unless --fixed-structure."""
    from bnrl.structure.discrete import DISCRETE_METHODS  # deferred: loads scipy, torch
    from bnrl.structure.learn import METHODS  # deferred: loads scipy, torch

    if method is not None and method not in (*METHODS, *DISCRETE_METHODS):
        raise ConfigError(f"unknown method {method!r}; choose one of {', '.join(dict.fromkeys((*METHODS, *DISCRETE_METHODS)))}")
    if data is not None and true is not None and not true.exists():
        raise ConfigError(f"--true {true}: no such file")
    regimes = None
    if regime_column is not None:
        if data_type.value == "discrete":
            raise ConfigError("--regime-column applies to continuous tables; drop it or --data-type discrete")
        kind, (table, regimes) = "continuous", read_regime_table(data, regime_column, na_values=na_values)
    else:
        kind, table = load_typed_table(data, data_type.value, max_states, na_values=na_values, allow_missing=True)
    truth = _read_any_graph(true) if true is not None else None
    averaged = not fixed_structure
    if not averaged and (bootstraps is not None or bootstrap_method is not None or jobs is not None):
        raise ConfigError("--bootstraps, --bootstrap-method and --jobs apply to a model averaged over structures; "
                          "drop them (or --fixed-structure)")
    bif_out = out is not None and out.name.lower().endswith(".bif")
    for path in [p for p in (model_out, out if bif_out else None) if p is not None]:
        _check_kind(path, kind)
    missing_method, missing_structure = _missing_options(kind, missing, missing_structure, averaged)
    from bnrl.structure.learn import DEFAULT_LEARN_SCORE, RL_METHODS, learn  # deferred: loads scipy, torch

    rl_named = iterations is not None or patience is not None or checkpoint is not None  # these imply RLSS_P
    if kind == "continuous" and score is None and (method or ("rlss_p" if rl_named else "auto")) in RL_METHODS:
        score = DEFAULT_LEARN_SCORE  # the non-Gaussian score (eq. 11 where residuals look Gaussian)
    if arcs_out is not None and (kind != "continuous" or (method or "auto") not in ("auto", "robust")):
        raise ConfigError("--arcs writes the auto / robust learner's arc strengths; for a discrete table the model "
                          "file holds them (--model)")
    options = {"n_iterations": iterations, "time_budget_s": time_budget, "patience": _patience(patience),
               "checkpoint": checkpoint, "regimes": regimes,
               "equivalent_sample_size": ess if kind == "discrete" else None}
    result = learn(method, table, seed=seed, kind=kind, score=score,
                   progress=sys.stderr.isatty() if progress is None else progress,
                   missing_structure=missing_structure,
                   **{k: v for k, v in options.items() if v is not None})  # None: not given
    report = {"method": result.method, "data_type": kind, "edges": result.graph.number_of_edges(),
              "seconds": round(result.seconds, 3), "is_cpdag": result.is_cpdag}
    if result.params.get("stop_reason"):  # RLSS: how far the search went, and the DP's certificate
        report.update(iterations=result.params["n_iter"], stop_reason=result.params["stop_reason"])
        cert = result.params.get("certificate")
        if cert:
            report["certificate"] = (f"optimal={cert['optimal']} (exact optimum {cert['optimum']:.6g})"
                                     if cert["status"] == "ok" else cert["status"])

    if "choice" in result.params:  # auto: which branch and why, in one line
        report["choice"] = result.params["choice"]
    _report_stability(report, result, arcs_out)
    if kind == "discrete":
        report["score"] = f"{result.params['score']} (lower is better)"
        if result.params.get("one_state"):
            report["one_state_columns"] = list(map(str, result.params["one_state"]))
        if "score_value" in result.params:
            report["score_value"] = result.params["score_value"]
        if result.params.get("structure") == "sem":  # holes: structural EM (bnrl.structure.discrete_missing)
            report["missing_structure"] = (f"structural EM, {result.params['sem_rounds']} round(s), DAG "
                                           f"{result.params['sem_chosen']} of best observed-data BIC kept (0: the "
                                           "available-case DAG)")
    elif is_dag(result.graph):
        # with missing cells: the structural-EM score, the BIC at EM's expected statistics
        report["bic"] = (result.params["score_value"] if result.params.get("missing_cells")
                         else BICScore(table).score(result.graph))
    if truth is not None:
        m = structure_metrics(result.graph, truth)
        report.update(shd=m["shd"], tpr=round(m["tpr"], 4), fdr=round(m["fdr"], 4))
    posterior = None
    if model_out is not None or bif_out:
        if averaged:
            posterior = average_model(result.graph, table, n_boot=bootstraps, method=bootstrap_method,
                                      score=score or "bic", equivalent_sample_size=ess, seed=seed, kind=kind,
                                      missing_method=missing_method, missing_structure=missing_structure,
                                      progress=sys.stderr.isatty() if progress is None else progress, n_jobs=jobs,
                                      variance=bootstrap_variance(result) if kind == "continuous" else "nonequal")
            report["structure"] = posterior.describe().split("interval: ")[1]
            report["strong_arcs"] = int((posterior.arcs["strength"] >= 0.5).sum())
        else:
            posterior = fit_model(result.graph, table, kind, equivalent_sample_size=ess, seed=seed,
                                  missing_method=missing_method, unseen=DEFAULT_UNSEEN if kind == "discrete" else None)
            report["structure"] = "on a fixed DAG"
    if out is not None:
        if bif_out:
            save_model(posterior, out)
        else:
            write_graph(result.graph, out)
        report["out"] = str(out)
    if model_out is not None:
        save_model(posterior, model_out)
        report["model"] = str(model_out)
    side = [p for p in (out if bif_out else None, model_out) if p is not None and kind == "discrete"]
    if side:  # the posterior written beside each BIF
        report["posterior"] = ", ".join(str(sidecar_path(p)) for p in side)
    if as_json:
        report["edge_list"] = [list(map(str, e)) for e in result.graph.edges()]
        typer.echo(json.dumps(report, indent=2, default=str))
        return
    for k, v in report.items():
        typer.echo(f"{k}: {v}")


def _report_stability(report: dict, result, arcs_out: Path | None) -> None:
    """The rank learner's resamples, its unstable arcs, the regimes' targets; ``--arcs`` writes the strengths."""
    arcs = result.params.get("arc_strength")
    if arcs is None:
        if arcs_out is not None:
            raise ConfigError("--arcs: this table went to the linear branch (an exact optimum, no resamples); "
                              "pass --method robust for arc strengths")
        return
    report["resamples"] = result.params["n_boot_done"]
    report["unstable_arcs_dropped"] = int((~arcs["kept"]).sum())
    if result.params.get("stopped"):
        report["stopped"] = result.params["stopped"]
    if result.params.get("regime_affected") is not None:  # the regimes' targets and their descendants
        report["regime_affected"] = ", ".join(map(str, result.params["regime_affected"])) or "none"
    if result.params.get("regime_targets") is not None:  # JCI: the context arcs, regime -> the nodes it moves
        report["regime_targets"] = "; ".join(f"{r}: {', '.join(map(str, t)) or 'none'}"
                                             for r, t in result.params["regime_targets"].items())
    if arcs_out is not None:
        atomic_write_frame(arcs, arcs_out, index=False)
        report["arcs"] = str(arcs_out)


def _read_any_graph(path: Path):
    """A DAG from a graph file (.json / .csv, :func:`bnrl.graphs.read_graph`) or a BIF network's structure."""
    import networkx as nx

    if path.name.lower().endswith((".bif", ".bif.gz")):
        net = read_bif(path)
        g = nx.DiGraph(net.edges())
        g.add_nodes_from(net.nodes())
    else:
        g = read_graph(path)
    return check_dag(g, name=path.name)


@app.command("fit")
def fit_cmd(
    graph: Path = typer.Argument(..., help="The DAG: .json (node-link, 'edges' or 'links'), .csv (adjacency) or a "
                                           ".bif network's structure."),
    data: Path = typer.Argument(..., help="The table (CSV/Parquet), one column per node of the graph."),
    out: Path = typer.Option(..., "--out", "-o", help="The model file: .bif (discrete data: posterior-mean CPTs, "
                             "and the posterior in model.posterior.json beside it) or .json (continuous data: the linear-Gaussian NIG posterior)."),
    data_type: DataType = typer.Option(DataType.auto, "--data-type", help="auto (by the columns), discrete or continuous."),
    max_states: int = typer.Option(50, "--max-states", help="Most states a discrete column may have."),
    na_values: str | None = typer.Option(None, "--na-values", help=NA_HELP),
    ess: float = typer.Option(1.0, "--ess", help="Discrete: the BDeu equivalent sample size of the Dirichlet prior."),
    missing: str | None = typer.Option(None, "--missing", help=MISSING_HELP),
    unseen: str | None = typer.Option(None, "--unseen", help="Discrete: how the parent configurations the table "
                                      "never shows are drawn: tied (as one row) or independent (default: "
                                      f"{FIT_UNSEEN})."),
) -> None:
    """Fit the parameter posterior of a graph you supply to a table and write the model file (.bif: with its
    posterior beside it, model.posterior.json)."""
    model_kind(out)
    dag = _read_any_graph(graph)
    kind, table = load_typed_table(data, data_type.value, max_states, na_values=na_values, allow_missing=True)
    _check_kind(out, kind)
    missing_method, _ = _missing_options(kind, missing, None, averaged=False)
    if unseen is not None:
        check_choice("--unseen", unseen, UNSEEN_ROWS)
    posterior = fit_model(dag, table, kind, equivalent_sample_size=ess, missing_method=missing_method, unseen=unseen)
    save_model(posterior, out)
    typer.echo(f"wrote {out} ({kind} network: {dag.number_of_nodes()} nodes, {dag.number_of_edges()} edges, "
               f"fitted on {len(table.codes) if kind == 'discrete' else len(table)} rows)")
    if hasattr(posterior, "missing_cells_"):  # a continuous table with holes (bnrl.models.lg_missing)
        typer.echo(posterior.describe())
    if kind == "discrete":
        typer.echo(f"wrote {sidecar_path(out)} (its Dirichlet posterior: `bnrl query {out.name}` answers with "
                   "intervals; keep the two files together)")


@app.command("orient")
def orient_cmd(
    graph: Path = typer.Argument(..., help="A DAG (.json node-link or .csv adjacency) from any learner."),
    data: Path = typer.Argument(..., help="The numeric table it was learnt from (CSV/Parquet)."),
    out: Path = typer.Option(..., "--out", "-o", help="Where to write the optimised graph (.json or .csv)."),
    fraction: float = typer.Option(1 / 20, "--fraction", help="Share of arcs deleted as weak / handled as inverse."),
    inverse: str = typer.Option("reverse", "--inverse", help="reverse or delete the arcs judged inverse."),
    preset: str = typer.Option("guarded", "--preset", help="guarded (linear judges, no BIC increase) or paper."),
    true: Path | None = typer.Option(None, "--true", help="The true DAG: report SHD before and after."),
    jobs: int = typer.Option(2, "--jobs", help="Parallel judge workers."),
) -> None:
    """Optimise the arcs of a learned DAG by causal-direction judgment (Sec 3.2, Fig 7; RLSS_CP's second stage)."""
    from bnrl.structure.arcs import optimise_arcs  # deferred: loads scipy, torch
    from bnrl.structure.rlss_cp import preset_options  # deferred: loads scipy, torch

    options = preset_options(preset, jobs)
    g, frame = read_graph(graph), load_table(data)
    result = optimise_arcs(g, frame, fraction=fraction, inverse=inverse, **options)
    write_graph(result.graph, out)
    changes = result.changes
    typer.echo(f"{len(result.accepted)} change(s) accepted, {len(result.undone)} undone; BIC "
               f"{result.score_before:.2f} -> {result.score_after:.2f}; wrote {out}")
    if len(changes):
        typer.echo(changes.to_string(index=False))
    if true is not None:
        truth = read_graph(true)
        typer.echo(f"SHD {structure_metrics(g, truth)['shd']} -> {structure_metrics(result.graph, truth)['shd']}")


@bench_app.command("structure")
def bench_structure(
    ctx: typer.Context,
    out: Path = typer.Option(Path("benchmarks/results/structure"), "--out", help="Results folder."),
    methods: str = typer.Option("rlss,rlss_p,rlss_hc,rlss_cp,pc,ges,hc,k2,notears,dagma,icalingam,directlingam,exact,obs",
                                "--methods", help="Comma-separated methods."),
    seeds: str = typer.Option("0,1,2,3,4", "--seeds", help="Comma-separated seeds."),
    noises: str = typer.Option("gaussian,nongaussian", "--noises", help="gaussian and/or nongaussian."),
    iterations: int | None = typer.Option(None, "--iterations", help="RLSS iterations (default: the config's)."),
    scores: str | None = typer.Option(None, "--scores", help="Comma-separated scores for the RL methods, each run "
                                      "once per score (bic, bic_equal, grss, nongauss); default: bic_equal on "
                                      "Gaussian, nongauss on non-Gaussian data."),
    patience: str | None = typer.Option(None, "--patience", help="RLSS early stopping (default: the config's), or "
                                        "'off' to run all --iterations (the paper: --iterations 20000 --patience off)."),
    backend: str = typer.Option("local", "--backend", help="local (process pool) or ray."),
    jobs: int = typer.Option(2, "--jobs", help="Parallel workers (local) or CPUs of a local Ray instance."),
    address: str | None = typer.Option(None, "--address", help="Join this Ray cluster instead of starting one."),
    ship: bool = typer.Option(False, "--ship", help="Also write the summary the notebooks plot to data/results/ (with the command, date and machine)."),
    generator: str = typer.Option("paper", "--generator", help="paper (the Figs 9-10 linear SEMs) or realistic "
                                  "(bnrl.data.realistic: regimes, heavy tails, monotone nonlinearities, measurement "
                                  "error, log-scale columns; its own grid of d, n and knob settings, the default "
                                  "learner beside the empty graph and DAGMA, DirectLiNGAM, PC, GES)."),
    cap: float = typer.Option(60.0, "--cap", help="--generator realistic: seconds a peer may take per cell."),
) -> None:
    """Reproduce Figs 9-10: every method x noise x seed; box plots and a summary table. Re-runs skip done cells.
    With --generator realistic, the realistic-table grid instead (--methods, --seeds, --jobs, --cap, --ship)."""
    if generator == "realistic":
        _bench_realistic(ctx, out, methods, seeds, jobs, cap, ship)
        return
    if generator != "paper":
        raise ConfigError(f"--generator must be paper or realistic, got {generator!r}")
    # deferred: loads scipy, torch
    from bnrl.experiments.structure import run_structure_benchmark, summarize_structure
    from bnrl.structure.learn import METHODS  # deferred: loads scipy, torch

    names = _choices(methods, METHODS, "method")
    seed_list = _integers(seeds, "--seeds")
    frame = run_structure_benchmark(out, names, noises=[x.strip() for x in noises.split(",") if x.strip()],
                                    seeds=seed_list, iterations=iterations, backend=backend, jobs=jobs,
                                    address=address,
                                    scores=None if scores is None else [x.strip() for x in scores.split(",")],
                                    **({} if patience is None else {"patience": _patience(patience) if patience != "off"
                                                                    else None}))
    typer.echo(summarize_structure(frame).to_string(float_format=lambda v: f"{v:.3g}"))
    typer.echo(f"wrote {out}/results.csv, summary.csv and shd_*.png")
    if ship:
        typer.echo(f"wrote {ship_structure(frame, _command_line(ctx))}")


def _bench_realistic(ctx, out: Path, methods: str, seeds: str, jobs: int, cap: float, ship: bool) -> None:
    """``bench structure --generator realistic``: :mod:`bnrl.experiments.realistic`'s grid."""
    from bnrl.experiments.realistic import (  # deferred: loads scipy, torch
        REALISTIC_METHODS,
        run_realistic_benchmark,
        summarize_realistic,
        verdicts,
    )

    default_methods = "rlss,rlss_p,rlss_hc,rlss_cp,pc,ges,hc,k2,notears,dagma,icalingam,directlingam,exact,obs"
    names = list(REALISTIC_METHODS) if methods == default_methods else _choices(methods, REALISTIC_METHODS, "method")
    if out == Path("benchmarks/results/structure"):
        out = Path("benchmarks/results/structure_realistic")
    frame = run_realistic_benchmark(out, methods=names, seeds=_integers(seeds, "--seeds"), cap_s=cap, jobs=jobs)
    summary = summarize_realistic(frame)
    typer.echo(summary.to_string(index=False, float_format=lambda v: f"{v:.3g}"))
    typer.echo(verdicts(summary).to_string(index=False))
    typer.echo(f"wrote {out}/results.csv, summary.csv and verdicts.csv")
    if ship:
        typer.echo(f"wrote {write_shipped(summary, 'realistic_summary', _command_line(ctx))}")


ALGOS = ("atma", "maddpg")


def _trainer(algo: str):
    check_choice("algo", algo, ALGOS, hint=f"unknown algorithm {algo!r}")
    import importlib

    return importlib.import_module(f"bnrl.marl.{algo}")


@app.command("train")
def train_cmd(
    env: str = typer.Option("spread", "--env", help="spread, line or formation."),
    algo: str = typer.Option("atma", "--algo", help="atma or maddpg."),
    agents: int = typer.Option(3, "--agents", help="Number of agents N (at least 2)."),
    episodes: int = typer.Option(5000, "--episodes", help="Training episodes."),
    seed: int = typer.Option(0, "--seed", help="Random seed."),
    out: Path = typer.Option(..., "--out", help="Run folder: log.csv, checkpoint.pt (resumes if present)."),
    num_envs: int = typer.Option(16, "--num-envs", help="Episodes collected at once (batched worlds); 1 = one "
                                                        "mpe2 environment. Same updates per transition either way."),
    progress: bool = typer.Option(True, "--progress/--no-progress", help="Show a progress bar."),
    hidden: str | None = typer.Option(None, "--hidden", help="Sec 3.4: each agent's fault probability redrawn "
                                      "every episode from this prior (bimodal or skewed)."),
    beliefs: str = typer.Option("none", "--beliefs", help="With --hidden: none, posterior (the exact posterior's "
                                "mean and sd appended to each observation) or oracle (the true factors)."),
    attention: str | None = typer.Option(None, "--attention", help="ATMA only: agent (attention over whole "
                                         "observations) or entity (over entity tokens: runs at any N, spread "
                                         "too); default: ATMAConfig's."),
) -> None:
    """Train ATMA or MADDPG on an MPE task (Sec 4.3); per-episode returns go to OUT/log.csv.

    With ``--hidden`` the actuators fault with a probability drawn anew every episode, and ``--beliefs`` says
    what the policy is told about it (Sec 3.4 Steps 5 and 8; ``bnrl control --hidden`` runs the result)."""
    from bnrl.envs.mpe import check_env_name, check_n_agents  # deferred: loads gymnasium, scipy

    check_env_name(env)
    check_n_agents(agents)
    if beliefs != "none" and hidden is None:
        raise ConfigError(f"--beliefs {beliefs} needs a hidden factor to be about: add --hidden bimodal (or skewed)")
    module = _trainer(algo)
    config_cls = module.ATMAConfig if algo == "atma" else module.MADDPGConfig
    extra = {}
    if attention is not None:
        if algo != "atma":
            raise ConfigError(f"--attention is ATMA's option; {algo} has no attention (drop --attention)")
        extra["attention"] = attention
    log = module.train(config_cls(env=env, n_agents=agents, episodes=episodes, seed=seed, out=str(out),
                                  num_envs=num_envs, progress=progress, hidden_prior=hidden, beliefs=beliefs,
                                  **extra))
    tail = log["return"].tail(min(500, len(log))).mean()
    typer.echo(f"{algo} on {env} with {agents} agents: {len(log)} episodes, mean return per agent over the "
               f"last {min(500, len(log))}: {tail:.2f}; log in {out / 'log.csv'}")


@app.command("evaluate")
def evaluate_cmd(
    run: Path = typer.Argument(..., help="A run folder written by `bnrl train`."),
    agents: int | None = typer.Option(None, "--agents", help="Team size to evaluate at (ATMA transfers)."),
    episodes: int = typer.Option(100, "--episodes", help="Evaluation episodes."),
    seed: int = typer.Option(1000, "--seed", help="Seed of the evaluation episodes."),
    render: Path | None = typer.Option(None, "--render", help="Also write one rolled-out episode as a GIF."),
) -> None:
    """Roll out a trained run's policy without learning and report the mean return per agent."""
    from bnrl.marl.checkpoints import load_checkpoint  # deferred: loads gymnasium, pettingzoo, scipy, torch

    meta = load_checkpoint(run)["meta"]
    module = _trainer(meta["algo"])
    frame = module.evaluate(run, n_agents=agents, episodes=episodes, seed=seed)
    typer.echo(f"{meta['algo']} trained on {meta['env']} with {meta['n_agents']} agents, evaluated with "
               f"{agents or meta['n_agents']}: mean return per agent {frame['return'].mean():.2f} "
               f"(sd {frame['return'].std(ddof=1) if len(frame) > 1 else 0.0:.2f}) over {len(frame)} episodes")
    if render is not None:
        from bnrl.plots import save_gif  # deferred: loads matplotlib

        frames: list = []
        module.evaluate(run, n_agents=agents, episodes=1, seed=seed, frames=frames)
        save_gif(frames, render)
        typer.echo(f"wrote {render} ({len(frames)} frames)")


@app.command("control")
def control_cmd(
    fault: str = typer.Option("0.9", "--fault", help="Mirror-fault probability: one for all agents, or one per "
                                                   "agent separated by commas (then --agents is their number)."),
    controller: str = typer.Option("thompson", "--controller", help="thompson, posterior, none or oracle."),
    policy: str = typer.Option("landmark", "--policy", help="landmark (scripted) or an ATMA run folder."),
    agents: int = typer.Option(3, "--agents", help="Number of agents when --fault is one number."),
    episodes: int = typer.Option(200, "--episodes", help="Episodes of the loop."),
    seed: int = typer.Option(0, "--seed", help="Random seed."),
    out: Path | None = typer.Option(None, "--out", help="Write the per-episode table to this CSV."),
    checkpoint: Path | None = typer.Option(None, "--checkpoint", help="Save the loop's state here every 50 "
                                                                      "episodes; a rerun resumes from it."),
    progress: bool = typer.Option(True, "--progress/--no-progress", help="Show a progress bar."),
    hidden: str | None = typer.Option(None, "--hidden", help="Hidden factors instead: each agent's fault drawn "
                                      "anew every episode from this prior (bimodal, skewed); runs --policy "
                                      "(landmark, belief_landmark or a run folder trained with beliefs, e.g. "
                                      "from `bnrl bench beliefs`) with its beliefs tracked."),
    beliefs: bool | None = typer.Option(None, "--beliefs/--no-beliefs", help="With --hidden: the policy must "
                                        "be (or not be) one trained to read the beliefs (default: its own)."),
    wiring: str | None = typer.Option(None, "--wiring", help="An actuator wiring instead (identity, mirrored, "
                                      "permuted, coupled, shared; bnrl.envs.wirings), the --fault on top: the loop "
                                      "re-learns it with RLSS_P and decides jointly (bnrl.control.coupled). "
                                      "--controller is then learnt (default), uncoupled, true_graph, oracle or none."),
    relearn_every: int = typer.Option(5, "--relearn-every", help="With --wiring: episodes between re-learns."),
) -> None:
    """Run the Sec 3.4 loop on spread with faulty actuators: learn the faults, correct the team's moves."""
    if hidden is not None:
        # deferred: loads gymnasium, pettingzoo, scipy, torch
        from bnrl.control.beliefs import run_beliefs_control

        frame = run_beliefs_control(policy, hidden, None if beliefs is None else ("posterior" if beliefs else "none"),
                                    episodes=episodes, seed=seed, progress=progress)
        typer.echo(f"{policy} on spread, hidden faults ~ {hidden}: mean return per agent {frame['return'].mean():.2f}; "
                   f"90% belief coverage at episode end {frame['coverage'].mean():.1%}, mean |belief - truth| "
                   f"{frame['abs_error'].mean():.3f}")
        if out is not None:
            atomic_write_frame(frame, out, index=False)
            typer.echo(f"wrote {out}")
        return
    import pandas as pd

    from bnrl.control import atma_policy, run_control  # deferred: loads gymnasium, pettingzoo, scipy, torch

    try:
        probs = [float(v) for v in fault.split(",") if v.strip()]
    except ValueError:
        raise ConfigError(f"--fault: cannot read {fault!r}; give probabilities like 0.9 or 0.1,0.5,0.9") from None
    if not probs:
        raise ConfigError("--fault needs at least one probability, e.g. 0.9")
    fault_prob = probs[0] if len(probs) == 1 else tuple(probs)
    n_agents = agents if len(probs) == 1 else len(probs)
    team = None if policy == "landmark" else atma_policy(policy)
    if wiring is not None:
        # deferred: loads gymnasium, pettingzoo, scipy, torch
        from bnrl.control.coupled import coupled_summary, run_coupled

        run = run_coupled(policy=team, wiring=wiring, fault_prob=fault_prob, n_agents=n_agents,
                          controller="learnt" if controller == "thompson" else controller, episodes=episodes,
                          relearn_every=relearn_every, seed=seed, progress=progress,
                          checkpoint=str(checkpoint) if checkpoint is not None else None)
        typer.echo("\n".join(coupled_summary(run)))
        if out is not None:
            atomic_write_frame(run.frame, out, index=False)
            typer.echo(f"wrote {out}")
        return
    frame = run_control(policy=team, fault_prob=fault_prob, n_agents=n_agents, controller=controller,
                        episodes=episodes, seed=seed, progress=progress,
                        checkpoint=str(checkpoint) if checkpoint is not None else None)
    tail = frame.tail(min(50, len(frame)))
    typer.echo(f"{controller} on spread, fault {fault}: mean return per agent over the last {len(tail)} episodes "
               f"{tail['return'].mean():.2f}; moves executed as wanted {tail['on_target'].mean():.1%}")
    end = frame.iloc[-1]
    for i in range(n_agents):
        a = f"agent_{i}"
        if pd.notna(end[f"fault_mean_{a}"]):
            typer.echo(f"  {a}: posterior fault probability {end[f'fault_mean_{a}']:.3f} "
                       f"(90% interval {end[f'fault_lower_{a}']:.3f} to {end[f'fault_upper_{a}']:.3f})")
    if out is not None:
        atomic_write_frame(frame, out, index=False)
        typer.echo(f"wrote {out}")


def _bench_out(out: Path | None, name: str, quick: bool) -> Path:
    """A bench command's results folder: ``--out``, else ``benchmarks/results/NAME`` (``results/quick/NAME`` for
    a ``--quick`` smoke run, which never overwrites or resumes into a real run's results)."""
    return out if out is not None else Path("benchmarks/results") / ("quick" if quick else "") / name


def _names(text: str | None, allowed, what: str) -> list[str] | None:
    return None if text is None else _choices(text, allowed, what)


def _ints(text: str | None, option: str) -> list[int] | None:
    return None if text is None else _integers(text, option)


QUICK_HELP = "A tiny run for the smoke test (results under benchmarks/results/quick/ unless --out)."


@bench_app.command("marl")
def bench_marl(
    ctx: typer.Context,
    out: Path | None = typer.Option(None, "--out", help="Results folder (default benchmarks/results/marl_grid)."),
    algos: str | None = typer.Option(None, "--algos", help="Comma-separated: atma, maddpg, maddpg_sched, random, atma_agent, atma_entity (ATMA with agent-level or entity-wise attention; atma is the default attention). Default: the published grid, atma,maddpg,maddpg_sched,random."),
    envs: str | None = typer.Option(None, "--envs", help="Comma-separated tasks (default spread,line,formation)."),
    seeds: str | None = typer.Option(None, "--seeds", help="Comma-separated seeds (default the published 0,...,9)."),
    episodes: int | None = typer.Option(None, "--episodes", help="Training episodes per run (default 5000)."),
    agents: int = typer.Option(3, "--agents", help="Team size N."),
    transfer: str = typer.Option("", "--transfer", help="Team sizes to evaluate ATMA at without retraining, e.g. 4,5,6."),
    backend: str = typer.Option("local", "--backend", help="local (process pool) or ray."),
    jobs: int | None = typer.Option(None, "--jobs", help="Parallel workers (local) or CPUs of a local Ray instance (default 2)."),
    address: str | None = typer.Option(None, "--address", help="Join this Ray cluster instead of starting one."),
    ship: bool = typer.Option(False, "--ship", help="Also write the summary the notebooks plot to data/results/ (with the command, date and machine)."),
    num_envs: int = typer.Option(16, "--num-envs", help="Episodes each trainer collects at once (1 = one mpe2 env)."),
    quick: bool = typer.Option(False, "--quick", help=QUICK_HELP),
) -> None:
    """Reproduce Figs 11-13 (return per episode, ATMA vs MADDPG vs random) and the transfer table."""
    import pandas as pd

    from bnrl.envs.mpe import check_env_name, check_n_agents  # deferred: loads gymnasium, scipy

    out = _bench_out(out, "marl_grid", quick)
    check_n_agents(agents)
    sizes = _integers(transfer, "--transfer")
    options = bench_options(marl_grid.QUICK, quick, algos=_names(algos, marl_grid.ALGOS, "algorithm"), seeds=_ints(seeds, "--seeds"),
                            envs=None if envs is None else [check_env_name(e.strip()) for e in envs.split(",")
                                                            if e.strip()], episodes=episodes, jobs=jobs)
    _, summary = marl_grid.run_marl_benchmark(out, n_agents=agents, backend=backend, address=address, transfer_sizes=sizes,
                                    num_envs=num_envs, **options)
    typer.echo(summary.to_string(index=False, float_format=lambda v: f"{v:.2f}"))
    if sizes and (out / "transfer.csv").exists():
        typer.echo(pd.read_csv(out / "transfer.csv").to_string(index=False, float_format=lambda v: f"{v:.2f}"))
    if (out / "claims.csv").exists() and len(claims := pd.read_csv(out / "claims.csv")):
        typer.echo(claims.to_string(index=False, float_format=lambda v: f"{v:.2f}"))
    typer.echo(f"wrote {out}/results.csv, summary.csv, claims.csv and returns_*.png")
    if ship and not quick:
        for path in ship_marl(out, _command_line(ctx), transfer=bool(sizes), n_agents=agents):
            typer.echo(f"wrote {path}")


@bench_app.command("marl_transfer")
def bench_marl_transfer(
    ctx: typer.Context,
    out: Path | None = typer.Option(None, "--out", help="Study folder (default benchmarks/results/marl_transfer_spread)."),
    seeds: str | None = typer.Option(None, "--seeds", help="Comma-separated seeds (default 0,1)."),
    episodes: int | None = typer.Option(None, "--episodes", help="Training episodes of every run (default 3000)."),
    sizes: str | None = typer.Option(None, "--sizes", help="Comma-separated team sizes to transfer to (default 4,5,6)."),
    jobs: int | None = typer.Option(None, "--jobs", help="Parallel workers (default 2)."),
    num_envs: int = typer.Option(16, "--num-envs", help="Episodes each trainer collects at once."),
    ship: bool = typer.Option(False, "--ship", help="Also write data/results/marl_transfer_spread.csv for notebook 06."),
    quick: bool = typer.Option(False, "--quick", help=QUICK_HELP),
) -> None:
    """Spread across team sizes over seeds: entity ATMA trained at N=3, run at N=4, 5, 6, beside ATMA trained
    at each N (entity and agent-level) and a random policy."""
    out = _bench_out(out, "marl_transfer_spread", quick)
    options = bench_options(transfer_grid.QUICK, quick, seeds=_ints(seeds, "--seeds"), episodes=episodes,
                            sizes=_ints(sizes, "--sizes"), jobs=jobs)
    _, wide, summary = transfer_grid.transfer_benchmark(out, num_envs=num_envs, **options)
    typer.echo(wide.to_string(index=False, float_format=lambda v: f"{v:.2f}"))
    typer.echo(summary.to_string(index=False, float_format=lambda v: f"{v:.2f}"))
    typer.echo(f"wrote {out}/transfer_seeds.csv")
    if ship and not quick:
        typer.echo(f"wrote {transfer_grid.ship_transfer(out, options.get('seeds', (0, 1)), _command_line(ctx))}")


@bench_app.command("control")
def bench_control(
    ctx: typer.Context,
    out: Path | None = typer.Option(None, "--out", help="Results folder (default benchmarks/results/control)."),
    policies: str | None = typer.Option(None, "--policies", help="Comma-separated: landmark, atma (default both)."),
    faults: str | None = typer.Option(None, "--faults", help="Comma-separated fault settings (default 0.0,0.3,0.6,0.9,mixed)."),
    seeds: str | None = typer.Option(None, "--seeds", help="Comma-separated seeds (default 0,1,2)."),
    episodes: int | None = typer.Option(None, "--episodes", help="Episodes of each loop (default 200)."),
    atma_episodes: int | None = typer.Option(None, "--atma-episodes", help="ATMA training episodes, fault-free (default 5000)."),
    backend: str = typer.Option("local", "--backend", help="local (process pool) or ray."),
    jobs: int | None = typer.Option(None, "--jobs", help="Parallel workers (default 2)."),
    ship: bool = typer.Option(False, "--ship", help="Also write the summary the notebooks plot to data/results/ (with the command, date and machine)."),
    quick: bool = typer.Option(False, "--quick", help=QUICK_HELP),
) -> None:
    """The Sec 3.4 loop's controllers against no correction and the oracle, per policy, fault and seed."""
    out = _bench_out(out, "control", quick)
    options = bench_options(control_grid.QUICK, quick, policies=_names(policies, control_grid.POLICIES, "policy name"),
                            faults=_names(faults, list(control_grid.FAULTS), "fault setting"), seeds=_ints(seeds, "--seeds"),
                            episodes=episodes, atma_episodes=atma_episodes, jobs=jobs)
    _, summary = control_grid.control_benchmark(out, backend=backend, **options)
    typer.echo(summary.to_string(index=False, float_format=lambda v: f"{v:.3f}"))
    typer.echo(f"wrote {out}/results.csv and summary.csv")
    if ship and not quick:
        typer.echo(f"wrote {write_shipped(summary, 'control_summary', _command_line(ctx))}")


@bench_app.command("beliefs")
def bench_beliefs(
    ctx: typer.Context,
    out: Path | None = typer.Option(None, "--out", help="Results folder (default benchmarks/results/beliefs)."),
    episodes: int | None = typer.Option(None, "--episodes", help="Training episodes of every variant (default 3000)."),
    seeds: str | None = typer.Option(None, "--seeds", help="Comma-separated seeds (default 0,1,2)."),
    priors: str | None = typer.Option(None, "--priors", help="Comma-separated hidden-factor priors (default bimodal,skewed)."),
    variants: str | None = typer.Option(None, "--variants", help="Comma-separated variants (default all: "
                                        "beliefs,none,oracle,maddpg_beliefs,thompson_commands)."),
    backend: str = typer.Option("local", "--backend", help="local (process pool) or ray."),
    jobs: int | None = typer.Option(None, "--jobs", help="Parallel workers (local) or CPUs of a local Ray instance (default 2)."),
    address: str | None = typer.Option(None, "--address", help="Join this Ray cluster instead of starting one."),
    num_envs: int = typer.Option(16, "--num-envs", help="Episodes each trainer collects at once."),
    warmup: int | None = typer.Option(None, "--warmup", help="Curriculum: episodes drawn from the bimodal prior "
                                      "first, on the other priors (default: a third of --episodes; 0: none)."),
    ship: bool = typer.Option(False, "--ship", help="Also write the summary and curves to data/results/."),
    quick: bool = typer.Option(False, "--quick", help=QUICK_HELP),
) -> None:
    """Beliefs as policy inputs: ATMA with/without/oracle factors, MADDPG, Thompson commands; beside them the
    scripted landmark team's gaps with no training."""
    out = _bench_out(out, "beliefs", quick)
    options = bench_options(beliefs_grid.QUICK, quick, variants=_names(variants, beliefs_grid.VARIANTS, "variant"), seeds=_ints(seeds, "--seeds"),
                            priors=None if priors is None else [p.strip() for p in priors.split(",") if p.strip()],
                            episodes=episodes, jobs=jobs)
    summary, gaps, scripted = beliefs_grid.beliefs_benchmark(out, num_envs=num_envs, backend=backend, address=address,
                                                warmup=warmup, **options)
    typer.echo(summary.to_string(index=False, float_format=lambda v: f"{v:.3f}"))
    typer.echo(gaps.T.to_string(header=False, float_format=lambda v: f"{v:.3f}"))
    typer.echo("scripted landmark team (no training), same episodes:")
    typer.echo(scripted.to_string(index=False, float_format=lambda v: f"{v:.3f}"))
    typer.echo(f"wrote {out}/summary.csv, gaps.csv, curves.csv, beliefs.csv and beliefs_scripted.csv")
    if ship and not quick:
        for path in beliefs_grid.ship_beliefs(out, _command_line(ctx), stem="beliefs_nowarmup" if warmup == 0 else "beliefs"):
            typer.echo(f"wrote {path}")


@bench_app.command("bayesrl_linear")
def bench_bayesrl_linear(
    ctx: typer.Context,
    out: Path | None = typer.Option(None, "--out", help="Results folder, resumable (default "
                                    "benchmarks/results/bayesrl_linear)."),
    horizon: int | None = typer.Option(None, "--horizon", help="Plant steps per run, a multiple of the 50-step "
                                       "episode (default 100000)."),
    seeds: int | None = typer.Option(None, "--seeds", help="Seeds per variant, 0..seeds-1 (default 10)."),
    variants: str | None = typer.Option(None, "--variants", help="Comma-separated variants of the linear task "
                                        "(bnrl.experiments.bayesrl_linear.VARIANTS; default psrl,ce): psrl, ce, "
                                        "oracle, psrl_lazy, psrl_inflated2, psrl_small_probe, ce_small_probe, "
                                        "psrl_mid_probe, ce_mid_probe, psrl_tight_prior, psrl_no_warmup, "
                                        "ce_no_warmup."),
    fit_from: int | None = typer.Option(None, "--fit-from", help="First T of the log-log fit (default horizon/100)."),
    jobs: int = typer.Option(1, "--jobs", help="Parallel workers."),
    ship: bool = typer.Option(False, "--ship", help="Also write the summary and thinned curves to data/results/."),
    quick: bool = typer.Option(False, "--quick", help="A smoke run (2 seeds, 500 steps, psrl, ce, oracle) under "
                               "benchmarks/results/quick/."),
) -> None:
    """Regret of Thompson-sampling LQ and its peers on the DC motor: log-log slopes with bootstrap intervals."""
    # deferred: loads gymnasium, pyro, scipy, torch
    from bnrl.experiments.bayesrl_linear import QUICK, VARIANTS, run_linear_grid, ship_linear

    out = out if out is not None else Path("benchmarks/results") / ("quick" if quick else "") / "bayesrl_linear"
    given = {"variants": None if variants is None else _choices(variants, list(VARIANTS), "variant"),
             "seeds": seeds, "horizon": horizon, "fit_from": fit_from}
    options = {**(QUICK if quick else {}), **{k: v for k, v in given.items() if v is not None}}
    table, curves = run_linear_grid(out, jobs=jobs, **options)
    typer.echo(table.to_string(index=False, float_format=lambda v: f"{v:.4g}"))
    typer.echo(f"wrote {out}/summary.csv and curves.csv")
    if ship and not quick:
        for path in ship_linear(table, curves, _command_line(ctx)):
            typer.echo(f"wrote {path}")


@bench_app.command("calibration")
def bench_calibration(
    out: Path = typer.Option(Path("benchmarks/results/calibration"), "--out", help="Results folder."),
    models: str | None = typer.Option(None, "--models", help="Comma-separated SBC models (default: all)."),
    replications: int = typer.Option(200, "--replications", help="SBC replications per model."),
    draws: int = typer.Option(99, "--draws", help="Posterior draws per replication (ranks 0..draws)."),
    seed: int = typer.Option(0, "--seed", help="Seed of the replications."),
    jobs: int = typer.Option(1, "--jobs", help="Parallel workers."),
) -> None:
    """Simulation-based calibration of every posterior the library offers: sbc.csv, ranks.csv, plots."""
    from bnrl.experiments.calibration import run_calibration  # deferred: loads torch and pyro
    from bnrl.models.calibration import SBC_CASES  # deferred: loads torch and pyro

    chosen = None if models is None else _choices(models, list(SBC_CASES), "SBC model")
    _, result = run_calibration(out, chosen, replications=replications, draws=draws, seed=seed, jobs=jobs)
    typer.echo(result.to_string(index=False, float_format=lambda v: f"{v:.4f}"))
    failed = sorted(result.loc[~result["passed"], "model"].unique())
    typer.echo(f"models failing SBC: {', '.join(failed)}" if failed else "every model passes SBC")
    typer.echo(f"wrote {out}/sbc.csv, ranks.csv and sbc_<model>.png")


BAYESRL_AGENTS = ("psrl", "psrl_hier", "psrl_hier_is", "rlsvi", "ucrl2", "qlearning", "oracle")
LINEAR_AGENTS = ("psrl", "ce", "oracle")


@app.command("bayesrl")
def bayesrl_cmd(
    env: str = typer.Option("riverswim", "--env", help="riverswim, deepsea or linear."),
    agent: str = typer.Option("psrl", "--agent", help="psrl, psrl_hier (RiverSwim's hierarchical prior, NUTS), "
                                                      "psrl_hier_is (the same prior by importance sampling), rlsvi, "
                                                      "ucrl2, qlearning or oracle; for linear: psrl, ce or oracle."),
    episodes: int = typer.Option(500, "--episodes", help="Episodes to play."),
    seed: int = typer.Option(0, "--seed", help="Random seed: same seed, same log."),
    out: Path = typer.Option(..., "--out", help="Run folder: log.csv and checkpoint.pt (a rerun resumes)."),
    size: int = typer.Option(10, "--size", help="DeepSea's N."),
    progress: bool = typer.Option(True, "--progress/--no-progress", help="Show a progress bar."),
) -> None:
    """Bayesian RL (Sec 3.4): one agent on one env; per-episode return and cumulative regret to OUT/log.csv."""
    if env == "linear":
        check_choice("agent", agent, LINEAR_AGENTS, hint=f"agent {agent!r} does not run on the linear task (psrl is "
                                                         "Thompson-sampling LQ control)")
        # deferred: loads gymnasium, pyro, scipy, torch
        from bnrl.experiments.bayesrl_linear import run_linear_logged

        log = run_linear_logged(agent, episodes, seed, out, progress)
    else:
        import torch

        from bnrl.experiments.bayesrl import ENVS, run_bayesrl  # deferred: loads gymnasium, torch

        check_choice("env", env, (*ENVS, "linear"), hint=f"unknown env {env!r}")
        _choices(agent, BAYESRL_AGENTS, "agent")
        torch.set_num_threads(1)  # the tabular posteriors are tiny: one thread is fastest
        log = run_bayesrl(env, agent, episodes, seed, out=out, progress=progress, size=size)
    typer.echo(f"{agent} on {env}: {len(log)} episodes, cumulative regret {log['regret'].iloc[-1]:.2f}, mean "
               f"return of the last {min(50, len(log))} {log['return'].tail(50).mean():.3f}; log in {out / 'log.csv'}")


@bench_app.command("bayesrl")
def bench_bayesrl(
    ctx: typer.Context,
    out: Path | None = typer.Option(None, "--out", help="Results folder (default benchmarks/results; the cells "
                                    "under OUT/bayesrl_grid/, resumable)."),
    seeds: int = typer.Option(20, "--seeds", help="RiverSwim seeds per agent."),
    deepsea_seeds: int = typer.Option(1, "--deepsea-seeds", help="Seeds per agent and DeepSea size."),
    hier_reference_seeds: int = typer.Option(3, "--hier-reference-seeds", help="Seeds of the hierarchical prior "
                                             "continuing its chain every episode (0: leave out)."),
    ratio_repeats: int = typer.Option(7, "--ratio-repeats", help="Repeats of the PSRL-vs-NumPy timing (the median "
                                      "ratio is reported)."),
    deepsea_sizes: str = typer.Option("10,20,30", "--deepsea-sizes", help="Comma-separated DeepSea sizes N."),
    hier: bool = typer.Option(True, "--hier/--no-hier", help="PSRL with the hierarchical prior (NUTS) in the grid."),
    backend: str = typer.Option("local", "--backend", help="local (process pool) or ray."),
    jobs: int = typer.Option(2, "--jobs", help="Parallel workers."),
    ship: bool = typer.Option(False, "--ship", help="Also write the summaries to data/results/ for notebook 07."),
    quick: bool = typer.Option(False, "--quick", help=QUICK_HELP),
) -> None:
    """RiverSwim regret (PSRL vs published, UCRL2, RLSVI, tuned Q-learning) and DeepSea learning times."""
    import pandas as pd

    from bnrl.experiments.bayesrl_bench import bayesrl_benchmark  # deferred: loads gymnasium, torch

    out = out if out is not None else Path("benchmarks/results") / ("quick" if quick else "")
    tables = bayesrl_benchmark(out, quick=quick, seeds=seeds, deepsea_seeds=deepsea_seeds,
                               hier_reference_seeds=hier_reference_seeds, ratio_repeats=ratio_repeats, jobs=jobs,
                               backend=backend, deepsea_sizes=_integers(deepsea_sizes, "--deepsea-sizes"), hier=hier,
                               command=_command_line(ctx) if ship else None)
    with pd.option_context("display.width", 160, "display.max_colwidth", 80):
        typer.echo(tables["riverswim"].to_string(float_format=lambda v: f"{v:.2f}"))
        typer.echo(tables["qlearning_grid"].to_string(index=False, float_format=lambda v: f"{v:.3g}"))
        typer.echo(tables["deepsea"].to_string(index=False, float_format=lambda v: f"{v:.2f}"))
        typer.echo(tables["figures"].to_string(index=False, float_format=lambda v: f"{v:.3g}"))
    typer.echo(f"wrote {out}/{'bayesrl_quick.csv' if quick else 'bayesrl.csv'}, bayesrl_riverswim.csv, "
               "bayesrl_qlearning_grid.csv and bayesrl_deepsea.csv")


@app.command("report")
def report(
    notebooks: Path = typer.Option(Path("notebooks"), "--notebooks", help="Folder of NN_name.py notebooks."),
    out: Path = typer.Option(Path("reports"), "--out", help="Folder for index.html and the pages."),
    quick: bool = typer.Option(True, "--quick/--full", help="Quick mode (BNRL_QUICK=1) shrinks every loop."),
    timeout: int = typer.Option(900, "--timeout", help="Seconds one cell may run."),
) -> None:
    """Execute every tutorial notebook and write a browsable HTML report (what `make demo` runs)."""
    summary = build_report(notebooks, out, quick=quick, timeout=timeout)
    for line in summary.lines():
        typer.echo(line)
    typer.echo(f"open {summary.index.resolve()} in a browser")
    if not summary.ok:
        raise typer.Exit(1)


_SHOW_WARNING = warnings.showwarning


def _warning_line(message, category, filename, lineno, file=None, line=None) -> None:
    if issubclass(category, BnrlWarning):
        typer.echo(f"warning: {message}", err=True)
    else:
        _SHOW_WARNING(message, category, filename, lineno, file, line)


def main() -> None:
    """Console entry point: run the app, turning any :class:`BnrlError` into one line on stderr (and each of
    bnrl's warnings into one ``warning:`` line)."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("always", BnrlWarning)
            warnings.showwarning = _warning_line
            app()
    except BnrlError as err:
        typer.echo(f"error: {err}", err=True)
        sys.exit(2)


def run_cli(*args) -> tuple[int, str, str]:
    """``bnrl ARGS`` in this process, through :func:`main` as the console runs it: ``(exit status, stdout,
    stderr)``. Many commands in one process pay Python's and the libraries' start-up once (tests, benchmarks)."""
    import contextlib
    import io

    out, err, argv = io.StringIO(), io.StringIO(), sys.argv
    sys.argv = ["bnrl", *map(str, args)]
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                main()
                code = 0
            except SystemExit as stop:
                code = stop.code if isinstance(stop.code, int) else (0 if stop.code is None else 1)
    finally:
        sys.argv = argv
    return code, out.getvalue(), err.getvalue()


if __name__ == "__main__":
    main()
