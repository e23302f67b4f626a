"""`l2s report` on small evaluations made here (the same commands as the 300-scenario ones,
with n = 2): every figure is written and every number on the page is the JSON's. RL settings
are left out of the evaluations (the world model's closed loop costs ~10 s a scenario on
these 2 cores); the report's RL path is tested with a fixed-goal proposer."""
import json
import shutil
from html.parser import HTMLParser
from pathlib import Path

import pytest

from l2s.cli import main
from l2s.sim.metrics import cr_success
from l2s.tools import report as R

POOL = Path(__file__).resolve().parents[2] / "shared/scenarios/commonroad-pool"
POOL_FILES = ("ZAM_Merge-1_1_T-1.xml",)          # a quick one, and not solved (time limit)
SETTINGS = ("B800", "B125", "B1")                 # B1 needs the fallback: strict != lenient


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    src = tmp_path_factory.mktemp("evals")
    for s in SETTINGS:
        assert main(["eval", "--setting", s, "--suite", "test", "--n", "2", "--seed", "0",
                     "--json", str(src / f"eval_{s}.json"), "--quiet"]) == 0
    pool = tmp_path_factory.mktemp("pool")
    for f in POOL_FILES:
        shutil.copy(POOL / f, pool / f)
    assert main(["eval", "--setting", "B125", "--scenario", str(pool), "--json",
                 str(src / "pool_B125.json"), "--quiet"]) == 0
    assert main(["bench", "planner", "--reps", "2", "--warmup", "0",
                 "--json", str(src / "bench_planner.json")]) == 0
    return src


@pytest.fixture(scope="module")
def made(inputs, tmp_path_factory):
    out = tmp_path_factory.mktemp("report")
    assert main(["report", "--from", str(inputs), "--out", str(out)]) == 0
    return out


class Cells(HTMLParser):
    """The table cells that name their source: (file, key, value, kind, text)."""

    def __init__(self):
        super().__init__()
        self.cells, self.paper, self.imgs, self._open = [], [], [], None

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "td" and "data-key" in a:
            self._open = [a["data-src"], a["data-key"], json.loads(a["data-value"]),
                          a["data-kind"], ""]
        elif tag == "td" and a.get("class") == "paper":
            self._open = ["paper", None, None, None, ""]
        elif tag == "img":
            self.imgs.append(a["src"])

    def handle_data(self, data):
        if self._open is not None:
            self._open[4] += data

    def handle_endtag(self, tag):
        if tag == "td" and self._open is not None:
            (self.paper if self._open[0] == "paper" else self.cells).append(tuple(self._open))
            self._open = None


def parse(made) -> Cells:
    p = Cells()
    p.feed((made / "index.html").read_text())
    p.close()
    return p


def test_every_figure_is_written(made):
    want = {"success.png", "feasible_share.png", "runtime.png", "index.html",
            *(f"candidates_{s}.png" for s in SETTINGS),
            *(f"pool_B125_{k}.png" for k in ("maps", "failures", "runtime"))}
    assert want <= {p.name for p in made.iterdir()}
    for name in want - {"index.html"}:
        data = (made / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and 5_000 < len(data) < 600_000, name
    assert set(parse(made).imgs) == want - {"index.html"}      # the page shows each of them


def test_every_number_on_the_page_is_the_jsons(inputs, made):
    cells = parse(made).cells
    docs = {}
    for src, key, value, kind, text in cells:
        doc = docs.setdefault(src, json.loads((inputs / src).read_text()))
        assert R._get(doc, key) == value, (src, key)
        assert text.strip() == R.fmt(value, kind).replace("&ndash;", "\u2013"), (src, key, text)
    seen = {(src, key) for src, key, *_ in cells}
    for s in SETTINGS:
        for key in ("success_rate", "success_rate_no_fallback", "collision_rate",
                    "outcome_shares.feasible", "runtime_ms.median", "samples_per_cycle",
                    "run.loadavg_start", "run.loadavg_end"):
            assert (f"eval_{s}.json", key) in seen, (s, key)
    assert ("pool_B125.json", "commonroad.cr_success_rate") in seen
    assert ("bench_planner.json", "scenes.straight4.B800.median_ms") in seen


def test_the_page_sets_the_papers_numbers_beside_them(made):
    page = (made / "index.html").read_text()
    assert R.PAPER_HARDWARE in page
    paper = [text for *_, text in parse(made).paper]
    # B125's row: the paper's 99 % success, 47.05 % feasible (its uniform bar), 4.03 ms mean
    assert "99.0 %" in paper and "47.0 %" in paper and "4.03" in paper


def test_pool_failure_causes_name_what_went_wrong(inputs):
    doc = json.loads((inputs / "pool_B125.json").read_text())
    causes = R.failure_causes(doc)
    unsolved = sum(1 for d in doc["episodes_detail"] if not cr_success(d))
    assert sum(causes.values()) == unsolved >= 1
    assert all(k.startswith(("goal not reached", "CommonRoad:", "refused:")) for k in causes)
    assert R.map_of("DEU_Gar-1_2_T-1") == "DEU_Gar"


def test_the_rl_picture_is_planned_around_the_proposers_goal():
    from l2s.sim.generator import generate_scenario

    class FixedGoal:            # the proposer's interface (world_model.inference.Proposer)
        calls = 0

        def reset(self):
            self.calls = 0

        def __call__(self, observation, reward, is_first):
            self.calls += 1
            return [0.0, 9.0, 1.5]

    proposer = FixedGoal()
    problem, result, cycle, _ = R.evasive_cycle("RL1", generate_scenario("test", 0, 0), proposer)
    assert result.stats.candidates == 27 and result.candidate_xy is not None
    assert proposer.calls > cycle >= 0


def test_a_paper_setting_missing_from_the_inputs_is_not_invented(inputs, made):
    """Only settings that were evaluated get a row: no paper-only row with made-up numbers."""
    page = (made / "index.html").read_text()
    assert "data-setting=RL2" not in page and "data-setting=B125" in page


def test_bad_input_is_one_line_naming_the_option(tmp_path, capsys):
    assert main(["report", "--from", str(tmp_path / "missing"), "--out", str(tmp_path)]) == 2
    assert "--from" in capsys.readouterr().err
    (tmp_path / "notes.json").write_text('{"hello": 1}')
    assert main(["report", "--from", str(tmp_path), "--out", str(tmp_path / "o")]) == 2
    assert "no l2s eval or bench JSON" in capsys.readouterr().err
    (tmp_path / "broken.json").write_text("{")
    assert main(["report", "--from", str(tmp_path), "--out", str(tmp_path / "o")]) == 2
    assert "broken.json" in capsys.readouterr().err


def test_an_eval_written_before_loads_were_recorded_gets_empty_load_cells():
    doc = {"run": {"source": "suite:test:3:0"}}
    inp = R.Inputs()
    inp.files[id(doc)] = "eval_B800.json"
    assert R.cell(inp, doc, "run.loadavg_start", "load", optional=True) == "<td>&ndash;</td>"
    doc["run"]["loadavg_start"] = [3.25, 2.0, 1.0]
    assert ">3.2</td>" in R.cell(inp, doc, "run.loadavg_start", "load", optional=True)
