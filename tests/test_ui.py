"""The web viewer end to end: the real stack over Zenoh on loopback, driven by headless
Chromium (Debian's /usr/bin/chromium through Playwright; .ci/run installs it). Screenshots
go to artifacts/ui/.

The suite is submitted while no simulator is up, so a run's page can be open before that run
drives: the test then starts the simulator and sees the page update without a reload.
"""
import re
import time
from pathlib import Path

import httpx
import pytest
from test_services import make_stack, wait_run

pytestmark = pytest.mark.integration
REPO = Path(__file__).resolve().parents[1]
ART = REPO / "artifacts" / "ui"
CHROMIUM = "/usr/bin/chromium"
TOKEN = "viewer-test-token"
AUTH = {"Authorization": f"Bearer {TOKEN}"}
COLOURS = {"feasible": "#2a9d8f", "invalid": "#8d99ae", "kinematic": "#e9c46a",
           "boundary": "#f4a261", "obstacle": "#e63946"}


@pytest.fixture(scope="module")
def browser():
    # no skip: a machine without chromium fails here, saying how to get it
    assert Path(CHROMIUM).exists(), f"{CHROMIUM} missing: apt-get install -y chromium"
    from playwright.sync_api import sync_playwright
    with sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=CHROMIUM, headless=True, args=[
            "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking"])
        try:
            yield b
        finally:
            b.close()


@pytest.fixture(scope="module")
def stack(tmp_path_factory):
    st = make_stack(tmp_path_factory.mktemp("ui"), simulators=0, world_model=False,
                    api_token=TOKEN).start()
    try:
        st.wait_ready(timeout=120, require={"planner": {"plan0"}, "gateway": {"gw0"}})
        yield st
    finally:
        st.stop()


@pytest.fixture(scope="module")
def suite(stack):
    """A suite with candidate sets stored, queued while no simulator is alive."""
    body = {"settings": ["B125", "B1"], "n": 2, "seed": 0, "store_candidates": True}
    assert httpx.post(f"{stack.url}/suites", json=body, timeout=30).status_code == 401
    r = httpx.post(f"{stack.url}/suites", json=body, headers=AUTH, timeout=30)
    assert r.status_code == 202, r.text
    sid = r.json()["suite_id"]
    runs = httpx.get(f"{stack.url}/runs", params={"suite_id": sid}, timeout=10).json()
    assert {r["status"] for r in runs} == {"queued"} and all(r["keep_candidates"] for r in runs)
    return {"id": sid, "runs": runs}


def start_simulator(stack) -> None:
    if "sim0" not in stack.procs:
        stack.spawn("simulator", "sim0")


def wait_suite_done(stack, sid, timeout=120.0) -> dict:
    start_simulator(stack)
    deadline = time.time() + timeout
    while time.time() < deadline:
        st = httpx.get(f"{stack.url}/suites/{sid}", timeout=10).json()
        if st["done"]:
            return st
        time.sleep(0.3)
    raise TimeoutError(f"suite {sid} not done after {timeout} s")


@pytest.fixture
def page(browser):
    ctx = browser.new_context(viewport={"width": 1280, "height": 860})
    pg = ctx.new_page()
    errors = []
    pg.on("pageerror", lambda exc: errors.append(str(exc)))
    yield pg
    ctx.close()
    assert errors == [], errors          # no script error on any page


def shot(pg, name: str) -> None:
    ART.mkdir(parents=True, exist_ok=True)
    pg.screenshot(path=str(ART / name))


def test_a_live_run_updates_the_open_page_without_reload(stack, suite, page):
    run = suite["runs"][0]
    page.goto(f"{stack.url}/ui/runs/{run['id']}")
    page.wait_for_selector("#view[data-mode='live']")
    page.wait_for_function("document.querySelector('#status')?.textContent === 'queued'")
    page.evaluate("window.__no_reload = 42")
    start_simulator(stack)
    # plan events arrive while it drives, then the stored run replaces the live view
    page.wait_for_function("+document.querySelector('#view').dataset.liveEvents > 0",
                           timeout=60_000)
    page.wait_for_selector("#view[data-mode='replay']", timeout=60_000)
    assert page.evaluate("window.__no_reload") == 42
    assert page.locator("#status").text_content() == "finished"
    live = int(page.locator("#view").get_attribute("data-live-events"))
    cycles = len(httpx.get(f"{stack.url}/runs/{run['id']}/cycles", timeout=10).json())
    assert 0 < live <= cycles


def test_the_suite_page_shows_progress_and_the_table(stack, suite, page):
    page.goto(f"{stack.url}/ui/suites/{suite['id']}")
    page.wait_for_selector("#table tbody tr")          # a first row as soon as a run ends
    status = wait_suite_done(stack, suite["id"])
    page.wait_for_selector("body[data-done='1']", timeout=60_000)
    for row in status["table"]:
        cells = page.locator(f"#table tr[data-setting='{row['setting']}'] td").all_text_contents()
        assert cells[1] == str(row["episodes"])
        assert cells[2] == f"{100 * row['success_rate']:.1f} %"
        assert cells[3] == f"{100 * row['success_rate_no_fallback']:.1f} %"
    assert page.locator("#runs tbody tr").count() == len(suite["runs"])
    shot(page, "suite.png")


def test_a_run_page_draws_ego_obstacles_and_the_coloured_candidate_set(stack, suite, page):
    wait_suite_done(stack, suite["id"])
    page.goto(f"{stack.url}/ui/suites/{suite['id']}")
    b125 = next(r for r in suite["runs"] if r["setting"] == "B125")
    page.wait_for_selector(f"#runs tr[data-run='{b125['id']}'] a")
    page.click(f"#runs tr[data-run='{b125['id']}'] a")
    page.wait_for_selector("#view[data-mode='replay']")
    ego0 = page.locator("#ego polygon.ego").get_attribute("points")
    steps = int(page.locator("#view").get_attribute("data-steps"))
    mid = steps // 2
    page.locator("#slider").fill(str(mid))          # moves the slider: an input event
    page.wait_for_function(f"document.querySelector('#view').dataset.step === '{mid}' && "
                           "+document.querySelector('#view').dataset.candidates > 0")
    assert page.locator("#ego polygon.ego").count() == 1
    assert page.locator("#ego polygon.ego").get_attribute("points") != ego0   # it drove
    assert page.locator("#obstacles polygon.obstacle").count() >= 1
    assert page.locator("#lanes polygon.lane").count() >= 1
    cands = page.locator("#cands polyline.cand")
    assert cands.count() == 125
    strokes = set(page.eval_on_selector_all("#cands polyline.cand", "els => els.map(e => "
                                            "e.classList[1] + ' ' + e.getAttribute('stroke'))"))
    classes = {s.split()[0] for s in strokes}
    assert "feasible" in classes and len(classes) >= 2, strokes
    assert all(COLOURS[s.split()[0]] == s.split()[1] for s in strokes)
    assert page.locator("#chosen polyline.chosen").count() == 1
    # the legend counts what is drawn
    n_feasible = page.locator("#cands polyline.cand.feasible").count()
    assert page.locator("#count-feasible").text_content() == f"({n_feasible})"
    shot(page, "run.png")
    # the pixels agree: the feasible colour is on screen
    png = page.locator("#view").screenshot()
    assert has_colour(png, (0x2a, 0x9d, 0x8f)), "no feasible-coloured pixel in the drawing"


def has_colour(png: bytes, rgb, tol: int = 40) -> bool:
    """Some pixel within tol of rgb (candidates are drawn half transparent on white)."""
    import io

    import numpy as np
    from PIL import Image
    img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), int)
    white = np.array([255, 255, 255])
    blended = 0.55 * np.array(rgb) + 0.45 * white
    return bool((np.abs(img - blended).max(-1) < tol).any())


def test_a_run_without_stored_candidates_still_shows_its_trajectory(stack, page):
    start_simulator(stack)
    r = httpx.post(f"{stack.url}/scenarios", headers=AUTH, timeout=30, json={
        "setting": "B125", "scenario": {"suite": "test", "seed": 0, "index": 3}})
    assert r.status_code == 202, r.text
    run = wait_run(stack.url, r.json()["run_id"])
    page.goto(f"{stack.url}/ui/runs/{run['id']}")
    page.wait_for_selector("#view[data-mode='replay']")
    page.locator("#slider").fill(page.locator("#slider").get_attribute("max"))
    points = page.locator("#trail polyline.trail").get_attribute("points").split()
    assert len(points) == len(run["trajectory"]["x"])
    assert page.locator("#cands polyline").count() == 0
    assert "without" in page.locator("#cand-note").text_content()


def test_unknown_ids_get_a_page_that_says_so(stack, page):
    for kind in ("runs", "suites"):
        resp = page.goto(f"{stack.url}/ui/{kind}/0123doesnotexist")
        assert resp.status == 404
        text = page.locator("h1").text_content()
        assert re.match(rf"No {kind[:-1]} 0123doesnotexist", text), text
        assert page.locator("a[href='/ui']").count() >= 1


def test_the_home_and_runs_pages_list_what_the_gateway_holds(stack, suite, page):
    page.goto(f"{stack.url}/ui")
    page.wait_for_selector(f"#suites tr[data-suite='{suite['id']}']")
    page.goto(f"{stack.url}/ui/runs")
    page.wait_for_selector(f"#runs tr[data-run='{suite['runs'][0]['id']}']")
