"""`legibot study build`: the jsPsych site, run in headless Chromium by two simulated participants.

The round trip: build the site for a tiny two-arrangement scenario (the build's own render path, with the
closed-loop planner swapped for hand-made runs so that no JAX compile is needed), serve it on 127.0.0.1,
let two participants click known answers in Debian's chromium (through selenium and chromium-driver),
collect each one's CSV from the download and from the page's data hook, and check that
`legibot study analyze` reads them and reports exactly those answers. The pinned jsPsych packages come
from npm into the build cache the first time (~/.cache/legibot_jax/jspsych).
"""

import contextlib
import csv
import functools
import http.server
import io
import json
import os
import shutil
import threading
import time
import warnings
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

import legibot_jax.sim
from legibot_jax.cli import main
from legibot_jax.evaluation.legibility import eq11_score
from legibot_jax.evaluation.render import render_study_stimuli
from legibot_jax.evaluation.study_site import assign_conditions, fetch_jspsych, person_labels
from legibot_jax.evaluation.handmade import polyline_trajectory
from legibot_jax.errors import InputError
from legibot_jax.scenario import load_scenario

CHROMIUM, CHROMEDRIVER = "/usr/bin/chromium", "/usr/bin/chromedriver"
SCENARIO = """name = "tiny-target{t}"
[robot]
xy = [0.0, 0.0]
yaw_deg = 0.0
radius = 0.3
[[goals]]
name = "table-0"
xy = [3.0, 0.6]
target = {a}
[[goals]]
name = "table-1"
xy = [3.0, -0.6]
target = {b}
[[observers]]
name = "person-0"
xy = [3.6, 0.6]
heading_deg = 180.0
[[observers]]
name = "person-1"
xy = [3.6, -0.6]
heading_deg = 180.0
{extra}
[obstacles]
circles = [[3.0, 0.6, 0.35], [3.0, -0.6, 0.35]]
segments = [[4.6, -3.0, 4.6, 3.0]]
"""
#: the test's own answer key: whom the robot serves in each arrangement, and the other person
TARGET = {"tiny-target0": "person-0", "tiny-target1": "person-1"}
OTHER = {"tiny-target0": "person-1", "tiny-target1": "person-0"}
ARRANGEMENT = {"tiny-target0": "table-0", "tiny-target1": "table-1"}
#: what each simulated participant answers, by scenario and partial (target / other / unsure)
PLANS = {
    "alice": {("tiny-target0", 1): "unsure", ("tiny-target0", 2): "other", ("tiny-target0", 3): "target",
              ("tiny-target1", 1): "target", ("tiny-target1", 2): "unsure", ("tiny-target1", 3): "target"},
    "bob": {("tiny-target0", 1): "other", ("tiny-target0", 2): "other", ("tiny-target0", 3): "unsure",
            ("tiny-target1", 1): "unsure", ("tiny-target1", 2): "target", ("tiny-target1", 3): "other"},
    "carol": {("tiny-target0", 1): "target", ("tiny-target0", 2): "target", ("tiny-target0", 3): "target",
              ("tiny-target1", 1): "other", ("tiny-target1", 2): "other", ("tiny-target1", 3): "unsure"},
}
#: a stand-in for the jatos.js that JATOS serves beside each component: the calls the study makes are recorded
JATOS_MOCK = """window.jatos = {studyResultId: "7", urlQueryParameters: {PROLIFIC_PID: "carol"}, calls: [],
  onLoad(cb) { setTimeout(cb, 10); },
  submitResultData(d) { this.calls.push(["submitResultData", d]); return Promise.resolve(); },
  endStudyAndRedirect(u) { this.calls.push(["endStudyAndRedirect", u]); },
  endStudy() { this.calls.push(["endStudy"]); }};
"""


def write_scenarios(d: Path, extra: str = "") -> list[str]:
    paths = []
    for t in (0, 1):
        p = d / f"tiny-target{t}.toml"
        p.write_text(SCENARIO.format(t=t, a=str(t == 0).lower(), b=str(t == 1).lower(), extra=extra))
        paths.append(str(p))
    return paths


def fake_run(scenario, planner):
    """A hand-made run: the legible one swings out to its table early, the baseline one goes straight first."""
    y = float(scenario.target_goal.xy[1])
    wps = [[0, 0], [1.2, 0.8 * np.sign(y)], [2.3, y]] if planner == "legible" else [[0, 0], [1.8, 0], [2.3, y]]
    return polyline_trajectory(wps, speed=0.9)


class FakeResult:
    def __init__(self, trajectory):
        self.trajectory = trajectory


@contextlib.contextmanager
def serve(root: Path):
    handler = functools.partial(_QuietHandler, directory=str(root))
    srv = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    th = threading.Thread(target=srv.serve_forever, daemon=True)
    th.start()
    try:
        yield f"http://127.0.0.1:{srv.server_port}"
    finally:
        srv.shutdown()
        srv.server_close()
        th.join(5)


class _QuietHandler(http.server.SimpleHTTPRequestHandler):
    requests: list = []

    def log_message(self, fmt, *args):
        _QuietHandler.requests.append(self.path)


def chromium(download_dir: Path):
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    assert Path(CHROMIUM).exists() and Path(CHROMEDRIVER).exists(), \
        "install Debian's chromium and chromium-driver (apt-get install -y chromium chromium-driver)"
    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    for a in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage", "--mute-audio",
              "--window-size=900,760", "--autoplay-policy=no-user-gesture-required", "--no-first-run",
              "--disable-background-networking", "--disable-component-update", "--disable-sync"):
        opts.add_argument(a)
    opts.add_experimental_option("prefs", {"download.default_directory": str(download_dir),
                                           "download.prompt_for_download": False})
    return webdriver.Chrome(service=Service(CHROMEDRIVER), options=opts)


def take_part(driver, url, pid, downloads: Path, screenshot: Path | None = None, width: int = 400) -> dict:
    """Click through the whole experiment as ``pid``, answering by PLANS; return what was seen and saved."""
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support import expected_conditions as EC
    from selenium.webdriver.support.ui import WebDriverWait

    wait = WebDriverWait(driver, 30, poll_frequency=0.05)

    def press(label):
        b = wait.until(EC.element_to_be_clickable((By.XPATH, f"//button[normalize-space()='{label}']")))
        b.click()
        wait.until(EC.staleness_of(b))

    driver.get(url)
    press("Start")
    seen = []
    for _ in range(2):
        press("Play the first clip")
        for k in (1, 2, 3):
            q = wait.until(EC.presence_of_element_located((By.CSS_SELECTOR, ".legibot-question")))
            scenario, partial = q.get_attribute("data-scenario"), int(q.get_attribute("data-partial"))
            assert partial == k                                         # the three partials, in order
            buttons = driver.find_elements(By.CSS_SELECTOR, "button.legibot-choice")
            assert len(buttons) == 3 and all(b.get_attribute("disabled") for b in buttons)   # locked while playing
            wait.until(lambda d: all(b.is_enabled() for b in buttons))  # …until the clip has ended
            video = driver.execute_script(
                "const v = document.getElementById('jspsych-video-button-response-stimulus');"
                "return {ended: v.ended, t: v.currentTime, w: v.videoWidth, shown: v.style.display !== 'none'};")
            assert video["ended"] and video["t"] > 0 and video["w"] == width and video["shown"], video   # the MP4 played
            if screenshot is not None:
                driver.save_screenshot(str(screenshot))
                screenshot = None
            intent = PLANS[pid][scenario, partial]
            observer = {"target": TARGET[scenario], "other": OTHER[scenario], "unsure": ""}[intent]
            btn = next(b for b in buttons if b.get_attribute("data-observer") == observer)
            btn.click()
            wait.until(EC.staleness_of(btn))
            seen.append((scenario, partial, intent))
    wait.until(lambda d: d.execute_script("return window.legibotResult && window.legibotResult.done"))
    result = driver.execute_script("const r = window.legibotResult; return {csv: r.csv, planner: r.planner, "
                                   "filename: r.filename, participant: r.participant};")
    driver.find_element(By.ID, "legibot-download").click()
    path = downloads / result["filename"]
    deadline = time.monotonic() + 20
    while not (path.exists() and not list(downloads.glob("*.crdownload"))) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert path.exists(), f"no download {path}: {sorted(os.listdir(downloads))}"
    result["download"] = path.read_text(encoding="utf-8")
    result["seen"] = seen
    return result


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    """Build the site, serve it, and run two participants through it."""
    d = tmp_path_factory.mktemp("study")
    scenarios = write_scenarios(d)
    (d / "done.html").write_text("<html><body>Thanks, you are done.</body></html>")
    calls = []

    def simulate(scenario, planner="legible", **kw):
        calls.append((scenario.name, planner))
        return FakeResult(fake_run(scenario, planner))

    downloads = d / "downloads"
    downloads.mkdir()
    with serve(d) as base, pytest.MonkeyPatch.context() as mp:
        mp.setattr(legibot_jax.sim, "simulate", simulate)
        completion = f"{base}/done.html?cc=C0DE"
        rc = main(["study", "build", *scenarios, "--planners", "legible,baseline", "--out", str(d / "site"),
                   "--trials", "2", "--seed", "3", "--fps", "5", "--completion-url", completion])
        assert rc == 0
        driver = chromium(downloads)
        try:
            shot = d / "question.png"
            alice = take_part(driver, f"{base}/site/index.html?participant=alice&n=0", "alice", downloads, shot)
            bob = take_part(driver, f"{base}/site/index.html?participant=bob&n=1", "bob", downloads)
            driver.find_element("xpath", "//button[normalize-space()='Finish']").click()
            deadline = time.monotonic() + 10
            while driver.current_url != completion and time.monotonic() < deadline:
                time.sleep(0.05)
            redirected = driver.current_url
        finally:
            driver.quit()
    out = os.environ.get("LEGIBOT_STUDY_SCREENSHOT")   # e.g. docs/study-question.png, to refresh the README's
    if out:
        shutil.copyfile(shot, out)
    return {"dir": d, "calls": calls, "alice": alice, "bob": bob, "redirected": redirected,
            "completion": completion, "screenshot": shot, "requests": list(_QuietHandler.requests)}


def expected_rows(pid, planner):
    return {(pid, planner, s, ARRANGEMENT[s], str(k), a) for (s, k), a in PLANS[pid].items()}


def test_two_participants_round_trip(study, capsys):
    d = study["dir"]
    assert sorted(study["calls"]) == sorted((s, p) for s in TARGET for p in ("legible", "baseline"))
    a, b = study["alice"], study["bob"]
    assert {a["planner"], b["planner"]} == {"legible", "baseline"}          # slots 0 and 1: one of each planner
    for r in (a, b):
        assert {s for s, _, _ in r["seen"]} == set(TARGET)                 # two trials: both arrangements
        assert r["download"] == r["csv"]                                    # the download is the hook's CSV
        assert r["csv"].splitlines()[0] == "participant,planner,scenario,arrangement,partial,answer"
        got = {tuple(row) for row in list(csv.reader(io.StringIO(r["csv"])))[1:]}
        assert got == expected_rows(r["participant"], r["planner"])        # exactly the clicked answers
    responses = d / "responses.csv"
    responses.write_text(a["download"] + "".join(b["download"].splitlines(keepends=True)[1:]))
    capsys.readouterr()
    assert main(["study", "analyze", str(responses), "--out", str(d / "analysis"), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["n_answers"] == 12 and summary["design"] == "between-subjects"
    with open(d / "analysis" / "participants.csv", newline="") as f:
        rows = {r["participant"]: r for r in csv.DictReader(f)}
    for r in (a, b):
        pid, planner = r["participant"], r["planner"]
        plan = PLANS[pid]
        rates = [np.mean([plan[s, k] == "target" for s in TARGET]) for k in (1, 2, 3)]
        unsure = [np.mean([plan[s, k] == "unsure" for s in TARGET]) for k in (1, 2, 3)]
        row = rows[pid]
        assert row["planner"] == planner and row["n_trials"] == "2"
        assert [float(row[f"correct_{k}"]) for k in (1, 2, 3)] == pytest.approx(rates)
        assert [float(row[f"unsure_{k}"]) for k in (1, 2, 3)] == pytest.approx(unsure)
        assert float(row["L"]) == pytest.approx(eq11_score(rates), abs=1e-5)
        parts = summary["per_planner"][planner]["partials"]
        assert [p["mean"] for p in parts] == pytest.approx(rates)
    assert study["redirected"] == study["completion"]                     # Finish goes to the completion URL


def test_site_is_self_contained(study):
    site = study["dir"] / "site"
    html = (site / "index.html").read_text()
    assert "http" not in html.replace("http-equiv", "")                  # no CDN: every script is local
    for js in ("lib/jspsych.js", "lib/plugin-video-button-response.js", "lib/plugin-preload.js",
               "lib/plugin-html-button-response.js", "config.js", "hooks.js", "experiment.js"):
        assert f'src="{js}"' in html and (site / js).is_file()
    got = {p.split("?")[0] for p in study["requests"]}
    assert all(p.startswith(("/site/", "/done.html", "/favicon.ico")) for p in got), got
    assert "/site/lib/jspsych.js" in got and any(p.endswith(".mp4") for p in got)
    m = json.loads((site / "study.json").read_text())
    assert m["packages"]["jspsych"].startswith("8.") and m["n_conditions"] == 4
    shot = Image.open(study["screenshot"])
    assert shot.size[0] >= 800
    px = np.asarray(shot.convert("RGB"))
    assert len(np.unique(px.reshape(-1, 3), axis=0)) > 50                  # the video frame, not a blank page


def test_counterbalancing():
    conds = assign_conditions(["legible", "baseline"], ["s1", "s2", "s3"], 2, seed=5)
    assert len(conds) == 2 * 6 and conds == assign_conditions(["legible", "baseline"], ["s1", "s2", "s3"], 2, seed=5)
    for j in range(0, len(conds), 2):                                      # every two slots: one of each planner
        assert {c["planner"] for c in conds[j:j + 2]} == {"legible", "baseline"}
    for p in ("legible", "baseline"):                                       # every order once per planner
        orders = [tuple(c["trials"]) for c in conds if c["planner"] == p]
        assert len(set(orders)) == 6 and all(len(set(o)) == 2 for o in orders)
    assert conds != assign_conditions(["legible", "baseline"], ["s1", "s2", "s3"], 2, seed=6)


def test_person_labels(tmp_path):
    scn = load_scenario(write_scenarios(tmp_path)[0])
    assert person_labels(scn, 0) == ["Me", "The person on my left"]        # person-1 sits at person-0's left
    assert person_labels(scn, 1) == ["The person on my right", "Me"]


# ---- bad input: a named error, exit 2, nothing left behind ------------------------------------------------

@pytest.fixture(scope="module")
def stimuli(tmp_path_factory):
    """Rendered stimuli DIR/<scenario>/<planner>/ at a tiny size."""
    d = tmp_path_factory.mktemp("stim")
    paths = write_scenarios(d)
    for p in paths:
        scn = load_scenario(p)
        for planner in ("legible", "baseline"):
            render_study_stimuli(scn, fake_run(scn, planner), 0, d / "stimuli" / scn.name / planner, fps=3,
                                 width=48, height=30, birdseye=False)
    return d, paths


def test_jatos_hooks(stimuli, tmp_path):
    """`--jatos`: the CSV goes to jatos.submitResultData, Finish to jatos.endStudyAndRedirect (a mock jatos.js)."""
    from selenium.webdriver.common.by import By

    d, paths = stimuli
    site = tmp_path / "site"
    url = "https://app.prolific.com/submissions/complete?cc=C0DE"
    assert main(["study", "build", *paths, "--stimuli", str(d / "stimuli"), "--out", str(site), "--jatos",
                 "--completion-url", url, "--seed", "1"]) == 0
    assert '<script src="jatos.js"></script>' in (site / "index.html").read_text()
    (site / "jatos.js").write_text(JATOS_MOCK)
    downloads = tmp_path / "downloads"
    downloads.mkdir()
    with serve(tmp_path) as base:
        driver = chromium(downloads)
        try:
            r = take_part(driver, f"{base}/site/index.html", "carol", downloads, width=48)
            slot = driver.execute_script("return window.legibotResult.slot")
            driver.find_element(By.XPATH, "//button[normalize-space()='Finish']").click()
            time.sleep(0.3)
            calls = driver.execute_script("return window.jatos.calls")
        finally:
            driver.quit()
    assert r["participant"] == "carol" and slot == 7                       # id and slot from JATOS
    assert calls == [["submitResultData", r["csv"]], ["endStudyAndRedirect", url]]
    got = {tuple(row) for row in list(csv.reader(io.StringIO(r["csv"])))[1:]}
    assert got == expected_rows("carol", r["planner"])


def _leftovers(parent: Path) -> list[str]:
    return [p.name for p in parent.iterdir() if ".build-" in p.name or ".old-" in p.name]


def test_build_from_stimuli_writes_h264(stimuli, tmp_path):
    import imageio_ffmpeg

    d, paths = stimuli
    out = tmp_path / "site"
    assert main(["study", "build", *paths, "--stimuli", str(d / "stimuli"), "--out", str(out)]) == 0
    mp4 = out / "stimuli" / "tiny-target1" / "baseline" / "observer_cut2_25-50.mp4"
    with warnings.catch_warnings():   # JAX warns on any fork; this one execs ffmpeg at once
        warnings.filterwarnings("ignore", message=r"os\.fork\(\) was called", category=RuntimeWarning)
        gen = imageio_ffmpeg.read_frames(str(mp4))
        meta = next(gen)
        frames = list(gen)
    gif = Image.open(mp4.with_suffix(".gif"))
    assert "h264" in meta["codec"] and meta["size"] == (48, 30) and len(frames) == gif.n_frames
    cfg = (out / "config.js").read_text()
    assert "observer_cut2_25-50.mp4" in cfg and "observer_cut2_25-50.gif" in cfg
    assert _leftovers(tmp_path) == []


def _bad(capsys, argv, *words):
    capsys.readouterr()
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert all(w in err for w in words), err
    return err


def test_bad_input(stimuli, tmp_path, capsys):
    d, paths = stimuli
    stim = str(d / "stimuli")
    out = tmp_path / "site"
    # a scenario without observers
    lone = tmp_path / "lone.toml"
    lone.write_text(SCENARIO.format(t=9, a="true", b="false", extra="").split("[[observers]]")[0]
                    + "[obstacles]\ncircles = []\n")
    _bad(capsys, ["study", "build", str(lone), paths[0], "--stimuli", stim, "--out", str(out)],
         "tiny-target9", "observers")
    # a planner that does not exist
    _bad(capsys, ["study", "build", *paths, "--planners", "legible,fancy", "--stimuli", stim, "--out", str(out)],
         "--planners", "fancy")
    # a missing cell of the design
    broken = tmp_path / "broken"
    shutil.copytree(d / "stimuli", broken)
    (broken / "tiny-target1" / "legible" / "observer_cut2_25-50.gif").unlink()
    _bad(capsys, ["study", "build", *paths, "--stimuli", str(broken), "--out", str(out)],
         "tiny-target1/legible/observer_cut2_25-50.gif", "missing")
    shutil.rmtree(broken / "tiny-target0" / "baseline")
    _bad(capsys, ["study", "build", *paths, "--stimuli", str(broken), "--out", str(out)],
         "tiny-target0/baseline/stimuli.json")
    # a viewpoint other than the stimuli's
    _bad(capsys, ["study", "build", *paths, "--viewpoint", "person-1", "--stimuli", stim, "--out", str(out)],
         "--viewpoint", "person-0")
    # more trials than scenarios
    _bad(capsys, ["study", "build", *paths, "--trials", "3", "--stimuli", stim, "--out", str(out)], "--trials")
    assert not out.exists() and _leftovers(tmp_path) == []
    # a non-empty out folder, unless --force
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    _bad(capsys, ["study", "build", *paths, "--stimuli", stim, "--out", str(out)], "--out", "--force")
    assert sorted(os.listdir(out)) == ["keep.txt"]
    assert main(["study", "build", *paths, "--stimuli", stim, "--out", str(out), "--force"]) == 0
    assert not (out / "keep.txt").exists() and (out / "index.html").is_file()
    assert _leftovers(tmp_path) == []


def test_failure_mid_build_leaves_nothing(stimuli, tmp_path, monkeypatch, capsys):
    import legibot_jax.evaluation.study_site as site_mod

    d, paths = stimuli
    real, n = site_mod.write_mp4, []

    def failing(path, frames, fps):
        n.append(path)
        if len(n) == 5:
            raise InputError(str(path), "an MP4 written by ffmpeg (imageio-ffmpeg)", "disk full")
        real(path, frames, fps)

    monkeypatch.setattr(site_mod, "write_mp4", failing)
    out = tmp_path / "new" / "deeper" / "site"
    _bad(capsys, ["study", "build", *paths, "--stimuli", str(d / "stimuli"), "--out", str(out)], "disk full")
    assert len(n) == 5 and os.listdir(tmp_path) == []                   # no site, no temp folder, no parents


def test_missing_npm_names_what_to_install(tmp_path, monkeypatch):
    monkeypatch.setattr(shutil, "which", lambda name: None)
    with pytest.raises(InputError) as e:
        fetch_jspsych(tmp_path / "cache" / "8.3.0")
    assert e.value.field == "npm" and "apt-get install npm" in str(e.value) and "jspsych@8" in str(e.value)
    assert not (tmp_path / "cache" / "8.3.0").exists()
    with pytest.raises(InputError) as e:                                    # --jspsych DIR without the packages
        from legibot_jax.evaluation.study_site import check_jspsych

        check_jspsych(tmp_path)
    assert e.value.field == "--jspsych" and "npm install jspsych@8" in str(e.value)
