"""ird-serve's HTTP API on tiny budgets: proposal, replanning, accept, undo and refusals.

The page's requests go through starlette's TestClient against the real app and design loop;
every refusal is checked to leave the history file byte for byte as it was.
"""

from __future__ import annotations

import socket

import pytest
import yaml

pytest.importorskip("starlette")
pytest.importorskip("httpx")

from helpers import TINY_DESIGN, TINY_IRD_ARGS, one_line_error
from starlette.testclient import TestClient  # noqa: E402

from hrirobust.core.artifacts import load_artifact  # noqa: E402
from hrirobust.envs.driving import core  # noqa: E402
from hrirobust.ird.history import load_history  # noqa: E402
from hrirobust.ird.page import most_divergent  # noqa: E402
from hrirobust.ird.serve import create_app  # noqa: E402
from hrirobust.ird.session import DesignSession  # noqa: E402

ENV = {"car0": [0.0, 0.75], "car1": [-0.13, 1.0], "cone0": [0.13, 0.5], "cone1": [-0.13, 1.5]}


@pytest.fixture(autouse=True)
def _eager(monkeypatch):
    monkeypatch.setenv("HRIROBUST_NO_COMPILE", "1")  # tiny plans: compiling would dominate


def _history(tmp_path, designs, mode="joint"):
    p = tmp_path / "design.yaml"
    p.write_text(yaml.safe_dump({"mode": mode, "designs": designs}, sort_keys=False))
    return p


@pytest.fixture
def served(tmp_path):
    """(client, session, history path) of a running app on a one-design joint history."""
    hist = _history(tmp_path, [{"env": ENV, "weights": dict(core.TRUE_WEIGHTS)}])
    session = DesignSession(hist, TINY_DESIGN, "infogain", tmp_path / "design.proposal", seed=0)
    with TestClient(create_app(session, ["testserver"])) as client:
        session.wait_open(0, timeout=120)
        yield client, session, hist


def _state(client):
    r = client.get("/api/state")
    assert r.status_code == 200
    return r.json()


def test_the_page_and_its_files_are_served(served):
    client, _, _ = served
    page = client.get("/")
    assert page.status_code == 200 and "/static/app.js" in page.text
    assert client.get("/static/app.js").status_code == 200
    assert client.get("/static/style.css").status_code == 200
    assert client.get("/api/world").json()["features"] == list(core.FEATURES)


def test_a_request_for_another_host_is_refused(served):
    client, _, _ = served  # DNS rebinding: a page of another site reaching the loopback server
    assert client.get("/api/state", headers={"host": "evil.example"}).status_code == 400


def test_the_first_proposal_opens_a_round(served):
    client, _, _ = served
    st = _state(client)
    assert st["round"] == 1 and not st["busy"] and st["phase"] == "waiting"
    assert st["names"] == list(core.FEATURES) and st["unit"] == "car"
    assert len(st["envs"]) == 2 and st["envs"][0] == ENV  # joint: the earlier environment too
    assert set(st["start"]) == set(core.FEATURES) and st["start"]["car"] == 1.0
    lo, hi = st["range"]
    assert lo < 1e-6 and hi > 1e6


def test_plan_follows_the_weights(served):
    client, _, _ = served
    st = _state(client)
    plans = {}
    for speed in (1e-6, 1.0, 1e6):
        r = client.post("/api/plan", json={"round": st["round"], "weights": {**st["start"], "speed": speed}})
        assert r.status_code == 200, r.text
        p = r.json()
        assert len(p["plans"]) == 2 and len(p["plans"][1]["ego"]) == 11
        assert p["plans"][1]["env"] == st["env"]
        w = {**st["start"], "speed": speed}
        f = p["plans"][1]["features"]
        assert p["plans"][1]["reward"] == pytest.approx(sum(w[n] * f[n] for n in core.FEATURES), rel=1e-3, abs=1e-3)
        terms = p["plans"][1]["terms"]  # the reward term by term, signed, with comparable shares
        assert list(terms) == list(core.FEATURES)
        for n in core.FEATURES:
            assert terms[n]["value"] == pytest.approx(w[n] * f[n], rel=1e-3, abs=1e-3)
        assert sum(t["value"] for t in terms.values()) == pytest.approx(p["plans"][1]["reward"], rel=1e-3, abs=1e-3)
        assert sum(t["share"] for t in terms.values()) == pytest.approx(1.0, abs=1e-3)
        assert terms["control"]["value"] <= 0 and terms["lane"]["value"] >= 0  # a penalty, a reward
        total = sum(abs(t["value"]) for t in terms.values())
        assert terms["speed"]["share"] == pytest.approx(abs(terms["speed"]["value"]) / total, abs=1e-3)
        assert set(p["terms"]) == set(core.FEATURES)  # and over all the question's environments
        plans[speed] = p["hash"]
    assert len(set(plans.values())) > 1  # the plan changes with the weights


def test_each_slider_spans_the_range_where_the_plan_changes(served):
    """Today's complaint: speed dragged from 6.9 to 3e-7 left the plan unchanged. Each slider's
    range is where moving that weight alone (from the round's start) changes the plan: its two
    ends plan differently, and a weight that changes nothing keeps the prior's range, flagged."""
    client, session, _ = served
    st = _state(client)
    lo, hi = st["range"]
    assert set(st["sliders"]) == set(core.FEATURES) - {"car"}
    changing = 0
    for n, r in st["sliders"].items():
        assert lo <= r["lo"] < r["hi"] <= hi
        if not r["changes"]:
            assert (r["lo"], r["hi"]) == (lo, hi)
            continue
        changing += 1
        ends = [client.post("/api/plan", json={"round": st["round"], "token": st["token"],
                                                "weights": {**st["start"], n: x}}).json() for x in (r["lo"], r["hi"])]
        assert ends[0]["hash"] != ends[1]["hash"], n
    assert changing >= 1


def test_slider_ranges_narrow_to_where_plans_differ():
    import math

    from hrirobust.ird.history import env_from_dict
    from hrirobust.ird.loop import DesignConfig
    from hrirobust.ird.page import slider_ranges

    cfg = DesignConfig(plan_iterations=6)
    r = slider_ranges(env_from_dict(ENV, "ENV"), dict(core.TRUE_WEIGHTS), core.FEATURES, "car", cfg)
    m = cfg.log_max  # narrower than the prior's [-m, m] in log: where speed moves the plan
    assert r["speed"]["changes"] and -m < math.log(r["speed"]["lo"]) < math.log(r["speed"]["hi"]) < m
    assert not r["fence"]["changes"]  # the plan never nears a fence here: no weight on it matters


def test_why_shows_divergent_samples(served):
    client, _, _ = served
    st = _state(client)
    r = client.get(f"/api/why?round={st['round']}")
    assert r.status_code == 200, r.text
    why = r.json()
    assert 1 <= len(why["samples"]) <= 3 and why["samples"][0]["map"]
    assert set(why["samples"][0]["weights"]) == set(core.FEATURES)
    assert client.get("/api/why?round=99").status_code == 409


def test_most_divergent_picks_the_extremes():
    import torch

    xy = torch.tensor([0.0, 0.1, 5.0, -5.0, 0.2])[:, None, None].expand(5, 4, 2)
    assert sorted(most_divergent(xy, 3)) == [0, 2, 3]


def test_accept_appends_one_entry_and_proposes_again(served, tmp_path):
    client, session, hist = served
    st = _state(client)
    w = {**st["start"], "speed": 3.5, "fence": 0.25}
    r = client.post("/api/accept", json={"round": st["round"], "weights": w})
    assert r.status_code == 200, r.text
    h = load_history(hist)  # the existing loader reads it, at once
    assert len(h.designs) == 2
    assert h.designs[1].weights == pytest.approx(w)
    assert [round(x, 6) for x in h.designs[1].env.tolist()] == [x for k in ENV for x in st["env"][k]]
    nxt = session.wait_open(st["round"], timeout=120)
    assert nxt["round"] == st["round"] + 1 and nxt["designs"] == 2 and len(nxt["envs"]) == 3
    rounds = sorted(p.name for p in (tmp_path / "design.proposal.rounds").iterdir())
    assert rounds == ["round001", "round002"]
    art = load_artifact(tmp_path / "design.proposal.rounds" / "round002", kind="ird-proposal")
    assert art.file("proposal.png").read_bytes()[:4] == b"\x89PNG" and art.meta["designs"] == 2
    assert load_artifact(tmp_path / "design.proposal", kind="ird-proposal").meta["designs"] == 2


def test_a_stale_round_is_refused_and_changes_nothing(served):
    client, session, hist = served
    st = _state(client)
    ok = client.post("/api/accept", json={"round": st["round"], "weights": st["start"]})
    assert ok.status_code == 200
    after = hist.read_bytes()
    again = client.post("/api/accept", json={"round": st["round"], "weights": st["start"]})  # a second tab
    assert again.status_code == 409 and "round 1" in again.json()["error"]
    session.wait_open(st["round"], timeout=120)
    stale = client.post("/api/accept", json={"round": st["round"], "weights": st["start"]})
    assert stale.status_code == 409 and "no longer open" in stale.json()["error"]
    assert client.post("/api/plan", json={"round": st["round"], "weights": st["start"]}).status_code == 409
    assert client.post("/api/undo", json={"round": st["round"]}).status_code == 409
    assert hist.read_bytes() == after and len(load_history(hist).designs) == 2


@pytest.mark.parametrize("weights, needle", [
    ({"speed": 1e9}, "outside the prior's range"),
    ({"speed": -1.0}, "positive"),
    ({"speed": "fast"}, "is not a number"),
    ({"speed": None}, "no weight given for speed"),
    ({"sped": 2.0}, "unknown feature"),
    ({"car": 2.0}, "car is the unit weight"),
])
def test_bad_weights_are_refused_with_a_message(served, weights, needle):
    client, _, hist = served
    st = _state(client)
    before = hist.read_bytes()
    for path in ("/api/plan", "/api/accept"):
        r = client.post(path, json={"round": st["round"], "weights": {**st["start"], **weights}})
        assert r.status_code == 400 and needle in r.json()["error"], r.text
    assert hist.read_bytes() == before
    assert _state(client)["round"] == st["round"]  # still open


def test_malformed_requests_are_refused(served):
    client, _, hist = served
    before = hist.read_bytes()
    assert client.post("/api/accept", content=b"{", headers={"content-type": "application/json"}).status_code == 400
    assert client.post("/api/accept", content=b'{"round": 1}', headers={"content-type": "text/plain"}).status_code == 415
    assert client.post("/api/accept", json=[1, 2]).status_code == 400
    assert client.post("/api/accept", json={"round": "one", "weights": {}}).status_code == 400
    assert hist.read_bytes() == before


def test_undo_takes_the_answer_back_and_asks_again(served):
    client, session, hist = served
    original = hist.read_bytes()
    st = _state(client)
    w = {**st["start"], "lane": 7.0}
    assert client.post("/api/accept", json={"round": st["round"], "weights": w}).status_code == 200
    nxt = session.wait_open(st["round"], timeout=120)
    assert nxt["can_undo"]
    r = client.post("/api/undo", json={"round": nxt["round"]})
    assert r.status_code == 200, r.text
    assert len(load_history(hist).designs) == 1
    back = session.wait_open(nxt["round"], timeout=120)
    assert back["env"] == st["env"] and back["start"]["lane"] == pytest.approx(7.0)
    assert back["designs"] == 1 and back["envs"] == st["envs"]
    # undo a design that came from the file: the belief is rebuilt without it
    assert client.post("/api/undo", json={"round": back["round"]}).status_code == 200
    first = session.wait_open(back["round"], timeout=120)
    assert first["designs"] == 0 and first["env"] == ENV and first["reasked"]
    assert first["start"] == pytest.approx(core.TRUE_WEIGHTS)
    assert load_history(hist).designs == ()
    nothing = client.post("/api/undo", json={"round": first["round"]})
    assert nothing.status_code == 409 and "nothing to undo" in nothing.json()["error"]
    assert original != hist.read_bytes()


def test_a_history_changed_outside_is_not_overwritten(served):
    client, _, hist = served
    st = _state(client)
    hist.write_text(hist.read_text() + "# edited by hand\n")
    edited = hist.read_bytes()
    r = client.post("/api/accept", json={"round": st["round"], "weights": st["start"]})
    assert r.status_code == 409 and "changed outside ird-serve" in r.json()["error"]
    assert hist.read_bytes() == edited


# --------------------------------------------------------------------------- the CLI's checks


def _snapshot(root):
    return {str(p.relative_to(root)): (p.read_bytes() if p.is_file() else "dir") for p in sorted(root.rglob("*"))}


@pytest.fixture
def busy_port():
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    s.listen(1)
    yield s.getsockname()[1]
    s.close()


@pytest.mark.parametrize("args, needle", [
    (["--port", "70000"], "--port 70000"),
    (["--port", "{busy}"], "in use"),
    (["--method", "best"], "unknown acquisition method 'best'"),
    (["--host", "192.0.2.1"], "cannot listen on 192.0.2.1"),  # an address of another machine
    (["--particles", "1"], "particles"),
    (["--set", "bogus=1"], "bogus"),
])
def test_bad_cli_input_exits_2_before_serving(tmp_path, cli, monkeypatch, busy_port, args, needle):
    monkeypatch.chdir(tmp_path)
    hist = _history(tmp_path, [])
    before = _snapshot(tmp_path)
    args = [a.format(busy=busy_port) for a in args]
    code, _, err = cli("ird-serve", "--history", hist, *TINY_IRD_ARGS, *args)  # the case last: it wins
    one_line_error(code, err, needle)
    assert _snapshot(tmp_path) == before


def test_missing_or_bad_history_exits_2(tmp_path, cli):
    code, _, err = cli("ird-serve", "--history", tmp_path / "nodir" / "none.yaml")  # a new one needs its directory
    one_line_error(code, err, "none.yaml")
    assert not (tmp_path / "nodir").exists()
    code, _, err = cli("ird-serve", "--history", tmp_path / "new.yaml", "--mode", "both")
    one_line_error(code, err, "--mode 'both'")
    assert not (tmp_path / "new.yaml").exists()
    code, _, err = cli("ird-serve", "--history", _history(tmp_path, [], mode="joint"), "--mode", "independent")
    one_line_error(code, err, "keeps its mode")
    bad = _history(tmp_path, [{"env": ENV, "weights": {"speed": -1.0}}])
    code, _, err = cli("ird-serve", "--history", bad)
    one_line_error(code, err, "weights.speed must be a positive")
    code, _, err = cli("ird-serve", "--history", bad, "--out", bad)
    assert code == 2


def test_an_empty_independent_history_starts_from_the_prior(tmp_path):
    hist = _history(tmp_path, [], mode="independent")
    session = DesignSession(hist, TINY_DESIGN, "random", tmp_path / "p", seed=1)
    with TestClient(create_app(session)) as client:
        st = session.wait_open(0, timeout=120)
        assert st["designs"] == 0 and len(st["envs"]) == 1 and not st["can_undo"]
        assert client.post("/api/accept", json={"round": st["round"], "weights": st["start"]}).status_code == 200
        nxt = session.wait_open(st["round"], timeout=120)
        assert len(nxt["envs"]) == 1 and nxt["designs"] == 1  # independent: the new one only
    h = load_history(hist)
    assert h.mode == "independent" and len(h.designs) == 1


def test_the_verb_serves_on_loopback_and_says_so(tmp_path):
    import json
    import os
    import subprocess
    import sys
    import time
    import urllib.request

    hist = _history(tmp_path, [{"env": ENV, "weights": dict(core.TRUE_WEIGHTS)}])
    proc = subprocess.Popen([sys.executable, "-c", "from hrirobust.cli.main import main; main()", "ird-serve",
                             "--history", str(hist), "--port", "0", *TINY_IRD_ARGS], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, cwd=tmp_path,
                            env={**os.environ, "HRIROBUST_NO_COMPILE": "1", "PYTHONUNBUFFERED": "1"})
    try:
        first, second = proc.stdout.readline(), proc.stdout.readline()
        assert first.startswith("ird-serve: http://127.0.0.1:"), first + proc.stderr.read()
        assert "listening on 127.0.0.1 only" in second
        url = first.split(": ", 1)[1].strip()
        deadline = time.monotonic() + 120
        while True:
            st = json.loads(urllib.request.urlopen(url + "api/state", timeout=10).read())
            if not st["busy"] or time.monotonic() > deadline:
                break
            time.sleep(0.2)
        assert st["round"] == 1 and st["names"] == list(core.FEATURES)
        assert (tmp_path / "design.proposal.rounds" / "round001" / "proposal.png").exists()
    finally:
        proc.terminate()
        proc.wait(30)
    assert proc.returncode == 0
    assert not (tmp_path / ".design.yaml.lock").exists()  # the history's writer lock is released


@pytest.mark.parametrize("mode", [None, "independent"])
def test_a_missing_history_starts_a_new_design(tmp_path, mode):
    """`ird-serve --history new.yaml` on a file that does not exist yet says so (stderr) and
    serves a new, empty design there rather than exiting 2."""
    import json
    import os
    import subprocess
    import sys
    import time
    import urllib.request

    hist = tmp_path / "new.yaml"
    proc = subprocess.Popen([sys.executable, "-c", "from hrirobust.cli.main import main; main()", "ird-serve",
                             "--history", str(hist), "--port", "0", *TINY_IRD_ARGS,
                             *(["--mode", mode] if mode else [])], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, cwd=tmp_path,
                            env={**os.environ, "HRIROBUST_NO_COMPILE": "1", "PYTHONUNBUFFERED": "1"})
    try:
        first = proc.stdout.readline()
        assert first.startswith("ird-serve: http://127.0.0.1:"), first + (proc.stderr.read() if proc.poll() else "")
        url = first.split(": ", 1)[1].strip()
        deadline = time.monotonic() + 120
        while True:
            st = json.loads(urllib.request.urlopen(url + "api/state", timeout=10).read())
            if not st["busy"] or time.monotonic() > deadline:
                break
            time.sleep(0.2)
        assert st["round"] == 1 and st["designs"] == 0 and st["mode"] == (mode or "joint")
        h = load_history(hist)
        assert h.designs == () and h.mode == (mode or "joint")
    finally:
        proc.terminate()
        proc.wait(30)
    err = proc.stderr.read()
    assert proc.returncode == 0, err
    assert "did not exist: starting a new design" in err and str(hist) in err


def test_deep_bad_and_oversized_bodies_are_refused_without_echo(served):
    client, _, hist = served
    before = hist.read_bytes()
    deep = client.post("/api/plan", content=b"[" * 60_000, headers={"content-type": "application/json"})
    assert deep.status_code == 400 and len(deep.content) < 200, deep.text[:200]
    big = client.post("/api/plan", content=b'{"round": 1, "pad": "' + b"x" * (70 << 10) + b'"}',
                      headers={"content-type": "application/json"})
    assert big.status_code == 413 and len(big.content) < 200
    upper = client.post("/api/plan", content=b"[1]", headers={"content-type": "Application/JSON; charset=utf-8"})
    assert upper.status_code == 400  # the type is read case-insensitively: a list, not a 415
    assert hist.read_bytes() == before


def test_a_cross_site_write_is_refused(served):
    client, _, hist = served
    st = _state(client)
    before = hist.read_bytes()
    answer = {"round": st["round"], "weights": st["start"]}
    for headers in ({"origin": "http://evil.example"}, {"sec-fetch-site": "cross-site"}):
        for path in ("/api/accept", "/api/undo"):
            r = client.post(path, json=answer, headers=headers)
            assert r.status_code == 403, (path, headers, r.text)
    assert hist.read_bytes() == before
    assert client.post("/api/plan", json=answer, headers={"origin": "http://testserver"}).status_code == 200


def test_a_tab_left_open_across_a_restart_is_refused_never_recorded(tmp_path):
    """Round numbers restart at 1 with every server run: the page names its round with the run's
    token, so an Accept from a tab of the previous run is refused (409) and the history is left
    as it was; the page's next look at /api/state sees a new token and reloads the round."""
    hist = _history(tmp_path, [{"env": ENV, "weights": dict(core.TRUE_WEIGHTS)}])
    old = DesignSession(hist, TINY_DESIGN, "infogain", tmp_path / "design.proposal", seed=0)
    with TestClient(create_app(old, ["testserver"])) as client:
        old.wait_open(0, timeout=120)
        stale = _state(client)
    before = hist.read_bytes()
    new = DesignSession(hist, TINY_DESIGN, "infogain", tmp_path / "design.proposal", seed=1)
    with TestClient(create_app(new, ["testserver"])) as client:
        new.wait_open(0, timeout=120)
        now = _state(client)
        assert now["round"] == stale["round"] and now["token"] != stale["token"]
        for path, body in (("/api/accept", {"weights": stale["start"]}), ("/api/undo", {}), ("/api/plan",
                                                                                          {"weights": stale["start"]})):
            r = client.post(path, json={"round": stale["round"], "token": stale["token"], **body})
            assert r.status_code == 409 and "restarted" in r.json()["error"], (path, r.text)
        assert client.get(f"/api/why?round={stale['round']}&token={stale['token']}").status_code == 409
        assert hist.read_bytes() == before
        ok = client.post("/api/accept", json={"round": now["round"], "token": now["token"], "weights": now["start"]})
        assert ok.status_code == 200, ok.text
