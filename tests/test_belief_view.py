"""The belief view's core: the batched junction tree, the belief state (every node's posterior with its
interval, as the library's query gives it), its layout, the query file it exports, and ``bnrl serve``'s
guards (token, port in use, a model that does not load, a node that cannot be drawn). The real-browser
tests are in test_browser_belief_view.py."""

import json
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request

import networkx as nx
import numpy as np
import pandas as pd
import pytest

from bnrl.cli import run_cli as bnrl
from bnrl.data import load_network, sample_network
from bnrl.errors import ConfigError, ModelError, QueryError
from bnrl.inference import query
from bnrl.inference.batched import batched_query
from bnrl.inference.junction import BatchedJunctionTree
from bnrl.models.cpt_structure import CPTStructure
from bnrl.models.posterior_file import DirichletNetwork
from bnrl.views.belief import BeliefState, layered_layout, read_query_file
from bnrl.whatif import average_model, fit_model, query_model, read_table, save_model


@pytest.fixture(scope="module")
def asia_csv(tmp_path_factory):
    """A table of asia's states written by pandas (None, NA and TRUE-like cells stay states), read back."""
    folder = tmp_path_factory.mktemp("asia")
    sample_network(load_network("asia"), 400, seed=0).to_csv(folder / "asia.csv", index=False)
    return folder, read_table(folder / "asia.csv")[1]


@pytest.fixture(scope="module")
def asia_model(asia_csv):
    folder, table = asia_csv
    path = folder / "model.bif"
    save_model(fit_model(load_network("asia"), table, "discrete"), path)
    return path


def _check_against_query(state: BeliefState, path, evidence, do, fixed_structure=None):
    beliefs = state.beliefs()
    for v in state.nodes:
        if v in evidence or v in do:
            continue
        ans, _ = query_model(path, [v], evidence=evidence, do=do, samples=state.samples, level=state.level,
                             seed=state.seed, structure=fixed_structure)
        got = beliefs["nodes"][v]
        for col in ("point", "mean", "lower", "upper"):
            np.testing.assert_allclose(got[col], ans[col].to_numpy(), atol=1e-10, err_msg=f"{v} {col}")


def test_junction_tree_equals_batched_query_on_alarm():
    alarm = load_network("alarm")
    post = DirichletNetwork.from_posterior(fit_model(alarm, sample_network(alarm, 300, seed=1), "discrete"))
    tree = BatchedJunctionTree(post.structure_)
    draws = post.posterior_samples(40, seed=2)
    evidence, do = {"HR": "HIGH", "BP": "LOW"}, {"CO": "LOW"}
    got = tree.marginals(draws, evidence, do)
    for v in post.structure_.nodes:
        if v in evidence or v in do:
            onehot = np.eye(post.structure_.card(v))[post.structure_.states[v].index({**evidence, **do}[v])]
            np.testing.assert_allclose(got[v], np.broadcast_to(onehot, got[v].shape), atol=1e-12)
            continue
        want = batched_query(post.structure_, draws, [v], evidence, do)
        np.testing.assert_allclose(got[v], want, atol=1e-12, err_msg=str(v))
    assert tree.treewidth < len(post.structure_.nodes) - 1


def test_junction_tree_on_a_forest_and_impossible_evidence():
    s = CPTStructure(["a", "b", "c"], {"a": ["0", "1"], "b": ["x", "y"], "c": ["0", "1"]},
                     {"a": [], "b": [], "c": ["a"]})
    cpts = {"a": np.array([[[0.3, 0.7]]]), "b": np.array([[[0.5, 0.5]]]), "c": np.array([[[1.0, 0.0], [0.2, 0.8]]])}
    tree = BatchedJunctionTree(s)
    got = tree.marginals(cpts, {"c": "1"})
    np.testing.assert_allclose(got["a"][0], [0.0, 1.0])
    np.testing.assert_allclose(got["b"][0], [0.5, 0.5])
    with pytest.raises(QueryError, match="probability zero"):
        tree.marginals(cpts, {"c": "1", "a": "0"})


def test_beliefs_equal_the_model_files_query_with_evidence_and_do(asia_model):
    state = BeliefState(asia_model, samples=300, seed=4)
    prior_smoke = state.beliefs()["nodes"]["smoke"]
    state.set("xray", "yes")
    _check_against_query(state, asia_model, {"xray": "yes"}, {})
    state.set("lung", "yes", mode="do")
    _check_against_query(state, asia_model, {"xray": "yes"}, {"lung": "yes"})
    state.clear("xray")
    # do(lung) leaves lung's parent where the prior had it
    np.testing.assert_allclose(state.beliefs()["nodes"]["smoke"]["mean"], prior_smoke["mean"], atol=1e-12)
    assert state.beliefs()["nodes"]["lung"]["mean"] == [0.0, 1.0]
    assert state.reset()["evidence"] == {} and state.beliefs()["do"] == {}
    json.dumps(state.beliefs())  # JSON-able as the front end gets it


def test_structure_averaged_model_pools_its_dags_as_its_query_does(asia_csv):
    folder, table = asia_csv
    model = average_model(load_network("asia"), table, n_boot=3, seed=0)
    path = folder / "averaged.bif"
    save_model(model, path)
    state = BeliefState(path, samples=200)
    state.set("dysp", "yes")
    _check_against_query(state, path, {"dysp": "yes"}, {})
    view = state.view()
    assert all(e["strength"] is not None and 0 <= e["strength"] <= 1 for e in view["edges"])
    assert "bootstrap" in state.interval


def test_a_bif_without_posterior_is_answered_exactly(tmp_path):
    src = load_network("asia")
    from pgmpy.readwrite import BIFWriter

    BIFWriter(src).write(tmp_path / "plain.bif")
    state = BeliefState(tmp_path / "plain.bif")
    state.set("either", "yes", mode="do")
    want = query(src, "dysp", do={"either": "yes"})
    got = state.beliefs()["nodes"]["dysp"]
    np.testing.assert_allclose(got["point"], [want[s] for s in got["states"]], atol=1e-10)
    assert got["lower"] == got["point"] and "no interval" in state.interval


def test_linear_gaussian_beliefs_equal_its_query(tmp_path):
    from bnrl.data import make_benchmark

    sem = make_benchmark(d=5, n=300, seed=0)
    sem.data.to_csv(tmp_path / "sem.csv", index=False)
    table = read_table(tmp_path / "sem.csv")[1]
    lg = fit_model(sem.dag, table, "continuous")
    save_model(lg, tmp_path / "lg.json")
    state = BeliefState(tmp_path / "lg.json", samples=200)
    order = [str(v) for v in nx.topological_sort(sem.dag)]
    state.set(order[0], 1.0, mode="do")
    state.set(order[-1], 0.5)
    for v in order[1:-1]:
        want = lg.query(v, evidence={order[-1]: 0.5}, do={order[0]: 1.0}, samples=200)
        got = state.beliefs()["nodes"][v]
        for col in ("point", "mean", "lower", "upper"):
            assert got[col] == pytest.approx(want[col], abs=1e-9), (v, col)
        assert got["spread"] > 0
    assert state.view()["nodes"][0]["states"] is None


def test_bad_actions_keep_the_state_and_say_why(asia_model):
    state = BeliefState(asia_model, samples=50)
    state.set("xray", "yes")
    before = state.beliefs()
    for action, words in [({"action": "set", "node": "lung", "state": "maybe"}, "no state"),
                          ({"action": "set", "node": "nope", "state": "yes"}, "unknown node"),
                          ({"action": "set", "node": "lung", "state": "yes", "mode": "sideways"}, "mode"),
                          ({"action": "jump"}, "unknown action"), (None, "unknown action")]:
        out = state.apply(action)
        assert words in out["error"], (action, out["error"])
        assert out["evidence"] == {"xray": "yes"} and out["nodes"] == before["nodes"]
    assert state.apply({"action": "clear", "node": "xray"})["error"] is None


def test_impossible_evidence_is_refused_with_the_beliefs_kept(tmp_path):
    s = CPTStructure(["a", "c"], {"a": ["0", "1"], "c": ["0", "1"]}, {"a": [], "c": ["a"]})
    net = DirichletNetwork(s, {"a": np.array([[1.0, 1.0]]), "c": np.array([[1e-300, 5.0], [5.0, 5.0]])})
    net.posterior_samples = lambda n, seed=0, nodes=None: {  # a deterministic CPT: c=0 is impossible given a=0
        "a": np.full((n, 1, 2), 0.5), "c": np.broadcast_to(np.array([[0.0, 1.0], [0.5, 0.5]]), (n, 2, 2))}
    state = BeliefState(net, samples=5)
    state.set("a", "0", mode="do")
    out = state.set("c", "0")
    assert "probability zero" in out["error"] and out["evidence"] == {} and out["do"] == {"a": "0"}


def test_a_node_with_too_many_states_is_a_clear_error():
    states = [f"s{k}" for k in range(30)]
    s = CPTStructure(["big"], {"big": states}, {"big": []})
    net = DirichletNetwork(s, {"big": np.ones((1, 30))})
    with pytest.raises(ConfigError, match="'big' has 30 states.*at most 24"):
        BeliefState(net)
    assert len(BeliefState(net, max_states=30, samples=10).beliefs()["nodes"]["big"]["mean"]) == 30


def test_model_files_that_do_not_load(tmp_path):
    (tmp_path / "junk.bif").write_text("not a network")
    (tmp_path / "junk.json").write_text("{")
    for path, words in [(tmp_path / "none.bif", "no such model file"), (tmp_path / "junk.bif", "BIF"),
                        (tmp_path / "junk.json", "junk.json"), (tmp_path / "model.txt", ".bif")]:
        with pytest.raises((ModelError, ConfigError), match=words):
            BeliefState(path)


def test_layout_is_layered_and_boxes_do_not_overlap():
    alarm = load_network("alarm")
    parents = {v: list(alarm.get_parents(v)) for v in nx.topological_sort(nx.DiGraph(alarm.edges()))}
    pos = layered_layout(parents)
    for v, ps in parents.items():
        assert all(pos[p][1] < pos[v][1] for p in ps), v
    rows = pd.DataFrame(pos, index=["x", "y"]).T
    for _, layer in rows.groupby("y"):
        xs = np.sort(layer.x.to_numpy())
        assert np.all(np.diff(xs) >= 176)


def test_the_exported_query_is_what_bnrl_query_answers(asia_model, tmp_path):
    state = BeliefState(asia_model, samples=200, seed=3)
    state.set("smoke", "yes")
    state.set("bronc", "no", mode="do")
    path = tmp_path / "query.json"
    path.write_text(json.dumps(state.query()))
    code, out, err = bnrl("query", asia_model, "--query", path, "--json")
    assert code == 0, err
    rows = pd.DataFrame(json.loads(out))
    assert set(rows.target) == set(state.nodes) - {"smoke", "bronc"}
    for r in rows.itertuples():
        got = state.beliefs()["nodes"][r.target]
        k = got["states"].index(r.state)
        assert (r.mean, r.lower, r.upper) == pytest.approx((got["mean"][k], got["lower"][k], got["upper"][k]),
                                                           abs=1e-9)  # to_json keeps 10 digits
    queries, options = read_query_file(path, {"samples": 1000})
    assert options["samples"] == 200 and list(queries.columns) == ["target", "evidence", "do"]
    for bad in ['{"targets": []}', '[1, 2]', '{"targets": ["lung"], "evidence": {"smoke": null}}', "{"]:
        path.write_text(bad)
        code, _, err = bnrl("query", asia_model, "--query", path)
        assert code == 2 and err.startswith("error:") and "Traceback" not in err, err
    code, _, err = bnrl("query", asia_model, "--query", path, "-t", "lung")
    assert code == 2 and "--query takes" in err


def test_serve_refuses_a_port_in_use_and_a_model_that_does_not_load(asia_model, tmp_path):
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen(1)
        port = taken.getsockname()[1]
        code, out, err = bnrl("serve", asia_model, "--port", port)
    assert code == 2 and f"port {port} on 127.0.0.1 is in use" in err and "Traceback" not in err + out
    from pgmpy.factors.discrete import TabularCPD
    from pgmpy.models import DiscreteBayesianNetwork
    from pgmpy.readwrite import BIFWriter

    wide = DiscreteBayesianNetwork()
    wide.add_node("zip")
    wide.add_cpds(TabularCPD("zip", 30, [[1 / 30]] * 30, state_names={"zip": [f"z{k}" for k in range(30)]}))
    BIFWriter(wide).write(tmp_path / "wide.bif")
    code, out, err = bnrl("serve", tmp_path / "wide.bif", "--port", 0)
    assert code == 2 and "'zip' has 30 states" in err and "Traceback" not in err + out
    (tmp_path / "broken.bif").write_text("network x {")
    code, out, err = bnrl("serve", tmp_path / "broken.bif", "--port", 0)
    assert code == 2 and err.startswith("error:") and "broken.bif" in err and "Traceback" not in err + out


def _get(url, data=None, headers=None):
    req = urllib.request.Request(url, data=data, headers=headers or {}, method="POST" if data else "GET")
    try:
        with urllib.request.urlopen(req, timeout=10) as r:
            return r.status, r.read().decode()
    except urllib.error.HTTPError as err:
        return err.code, err.read().decode()


def test_serve_answers_only_with_its_token(asia_model):
    proc = subprocess.Popen([sys.executable, "-m", "bnrl.cli", "serve", str(asia_model), "--port", "0",
                             "--samples", "100"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        url = None
        deadline = time.time() + 60
        while url is None and time.time() < deadline:
            line = proc.stdout.readline()
            if line.startswith("open "):
                url = line.split()[1]
            assert line or proc.poll() is None, "bnrl serve stopped before printing its URL"
        base, token = url.split("/?token=")
        assert base.startswith("http://127.0.0.1:") and len(token) >= 24
        for path in ["/", "/belief_view.js", "/api/view", "/?token=wrong", "/favicon.ico", "/api/view?token="]:
            code, body = _get(base + path)
            assert code == 403 and "token" in body and "asia" not in body and "xray" not in body, (path, body)
        assert _get(base + "/api/action", data=b'{"action": "reset"}')[0] == 403
        code, body = _get(url)
        assert code == 200 and "belief_view.js" in body
        code, body = _get(base + "/api/view", headers={"X-Bnrl-Token": token})
        assert code == 200 and "xray" in json.loads(body)["beliefs"]["nodes"]
        code, body = _get(base + "/api/action", data=b'{"action": "set", "node": "xray", "state": "yes"}',
                          headers={"X-Bnrl-Token": token, "Content-Type": "application/json"})
        assert code == 200 and json.loads(body)["evidence"] == {"xray": "yes"}
        code, body = _get(base + "/api/action", data=b"not json", headers={"X-Bnrl-Token": token})
        assert code == 200 and "unknown action" in json.loads(body)["error"]
    finally:
        proc.terminate()
        proc.wait(timeout=20)


def test_widget_answers_front_end_messages_and_calls_from_code(asia_model):
    from bnrl.views import BeliefWidget, view_screenshot

    w = BeliefWidget(asia_model, samples=100)
    assert {n["id"] for n in w.view["nodes"]} == set(w.state.nodes)
    w._on_message(w, {"action": "set", "node": "xray", "state": "yes", "mode": "evidence"}, [])
    assert w.beliefs["evidence"] == {"xray": "yes"}
    w.intervene("smoke", "no")
    assert w.query()["do"] == {"smoke": "no"} and "smoke" not in w.query()["targets"]
    w._on_message(w, {"action": "set", "node": "xray", "state": "sometimes"}, [])
    assert "no state" in w.beliefs["error"] and w.beliefs["evidence"] == {"xray": "yes"}
    assert w.clear("xray")["evidence"] == {} and w.reset()["do"] == {}
    assert view_screenshot().data[:4] == b"\x89PNG"
