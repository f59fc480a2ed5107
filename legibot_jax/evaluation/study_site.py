r"""``legibot study build``: the user study as a static jsPsych 8 experiment, built from the stimuli.

The design is the paper's (Section IV): the planner is **between** subjects (each participant sees one
planner's runs), the three partials are **within** subjects (every trial shows the 0–25, 25–50 and
50–75 % cuts in turn), and each participant gets ``trials`` different scenarios (arrangements) in a
random order. After each clip the participant answers "Which person is the robot moving towards?" with
one button per seated person plus "Not sure"; the answer is coded ``target`` (the scenario's target
observer O*), ``other`` or ``unsure``, which is exactly what :func:`~legibot_jax.evaluation.study.read_responses`
reads.

**Counterbalancing.** The build writes a list of conditions (planner × ordered choice of scenarios),
shuffled with ``seed`` and interleaved so that every run of ``len(planners)`` consecutive slots holds
each planner once and every ``len(planners) · K`` slots hold every condition once (``K`` orders, at
most :data:`MAX_ORDERS`). Participant slot ``n`` (the URL parameter ``?n=``, else JATOS' study result
id, else a random draw) gets condition ``n mod len``.

**Self-contained.** The site holds the pinned jsPsych packages (:data:`JSPSYCH_PACKAGES`, from npm at
build time into a cache, or from ``--jspsych DIR``), the stimuli as MP4 (H.264, written with the ffmpeg
that ships inside the ``imageio-ffmpeg`` wheel) and GIF (the fallback the page switches to if a browser
cannot play the MP4), and needs nothing from the network when it runs: ``python -m http.server``
in the folder is enough.

**All or nothing.** Every input is checked before anything is written; the site is built in a temporary
folder beside ``out`` and renamed onto it at the end, so a failed build leaves no partial site.
"""

from __future__ import annotations

import contextlib
import dataclasses
import itertools
import json
import math
import os
import re
import shutil
import subprocess
import tempfile
import warnings
from importlib import resources
from pathlib import Path

import numpy as np

from legibot_jax import sim
from legibot_jax.errors import InputError
from legibot_jax.evaluation.observer import observer_index
from legibot_jax.evaluation.render import check_fps, render_study_stimuli
from legibot_jax.scenario import Scenario, load_scenario

#: The npm packages the site needs, pinned. jsPsych 8 and the plugins' 2.x line belong together.
JSPSYCH_PACKAGES = {
    "jspsych": "8.3.0",
    "@jspsych/plugin-preload": "2.1.0",
    "@jspsych/plugin-html-button-response": "2.1.0",
    "@jspsych/plugin-video-button-response": "2.1.1",
}
#: Files copied from each package into ``site/lib/`` (source inside the package → name in ``lib/``).
_LIB_FILES = {
    "jspsych": {"dist/index.browser.min.js": "jspsych.js", "css/jspsych.css": "jspsych.css"},
    "@jspsych/plugin-preload": {"dist/index.browser.min.js": "plugin-preload.js"},
    "@jspsych/plugin-html-button-response": {"dist/index.browser.min.js": "plugin-html-button-response.js"},
    "@jspsych/plugin-video-button-response": {"dist/index.browser.min.js": "plugin-video-button-response.js"},
}
#: Planners a study can show (those :func:`legibot_jax.sim.simulate` knows).
PLANNERS = ("legible", "baseline")
#: The question on every clip screen.
QUESTION = "Which person is the robot moving towards?"
#: Most scenario orders kept per planner (more are sampled, seeded).
MAX_ORDERS = 720
_TEMPLATES = ("index.html", "experiment.js", "style.css")
_NPM_HINT = ("Node.js's npm on PATH (Debian/Ubuntu: `apt-get install npm`; or https://nodejs.org), which fetches "
             + " ".join(f"{k}@{v}" for k, v in JSPSYCH_PACKAGES.items())
             + " at build time; or --jspsych DIR, a folder with node_modules/ from `npm install "
             + " ".join(f"{k}@{v}" for k, v in JSPSYCH_PACKAGES.items()) + "`")


@contextlib.contextmanager
def _exec_quietly():
    """Silence JAX's "os.fork() was called" warning around fork+exec of npm / ffmpeg: the child runs
    another program at once, so the threads JAX warns about are never used in it."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=r"os\.fork\(\) was called", category=RuntimeWarning)
        yield


# ---- jsPsych from npm ------------------------------------------------------------------------------------

def jspsych_cache_dir() -> Path:
    """Where fetched jsPsych packages are kept: ``$LEGIBOT_JSPSYCH_CACHE``, else
    ``~/.cache/legibot_jax/jspsych``; one subfolder per jsPsych version (``8.3.0/node_modules``)."""
    root = os.environ.get("LEGIBOT_JSPSYCH_CACHE") or str(Path.home() / ".cache" / "legibot_jax" / "jspsych")
    return Path(root) / JSPSYCH_PACKAGES["jspsych"]


def _package_version(node_modules: Path, name: str) -> str | None:
    try:
        return json.loads((node_modules / name / "package.json").read_text(encoding="utf-8")).get("version")
    except (OSError, ValueError):
        return None


def check_jspsych(node_modules, *, exact: bool = True, field: str = "--jspsych") -> Path:
    """Check that ``node_modules`` holds the packages of :data:`JSPSYCH_PACKAGES` with their files.

    Args:
        node_modules: A ``node_modules`` folder, or a folder that contains one.
        exact: Require the pinned versions; otherwise the same major version.
        field: The option to name in an error.

    Returns:
        The ``node_modules`` folder.

    Raises:
        InputError: a package or one of its files is missing, or has another version.
    """
    nm = Path(node_modules)
    if (nm / "node_modules").is_dir():
        nm = nm / "node_modules"
    for name, want in JSPSYCH_PACKAGES.items():
        got = _package_version(nm, name)
        if got is None:
            raise InputError(field, f"a node_modules folder with {name} {want} (from `npm install {name}@{want}`)",
                             f"{nm}: {name} is missing")
        if (got != want) if exact else (got.split(".")[0] != want.split(".")[0]):
            raise InputError(field, f"{name} {want if exact else want.split('.')[0] + '.x'}", f"{nm}: {name} {got}")
        for src in _LIB_FILES[name]:
            if not (nm / name / src).is_file():
                raise InputError(field, f"{name}'s file {src}", f"{nm / name / src} is missing")
    return nm


def fetch_jspsych(cache=None) -> Path:
    """The pinned jsPsych packages' ``node_modules``, fetched with ``npm install`` into the cache once.

    npm installs into a temporary folder beside the cache entry, which is renamed into place only when
    complete (a concurrent build that got there first wins; its copy is checked and used).

    Args:
        cache: The cache folder for this version (default :func:`jspsych_cache_dir`).

    Returns:
        The cache's ``node_modules`` folder.

    Raises:
        InputError: npm is missing, or ``npm install`` failed (its last output lines are included).
    """
    entry = Path(cache) if cache is not None else jspsych_cache_dir()
    try:
        return check_jspsych(entry, field="cache")
    except InputError:
        pass
    npm = shutil.which("npm")
    if npm is None:
        raise InputError("npm", _NPM_HINT, "npm not found on PATH")
    entry.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{entry.name}.npm-", dir=entry.parent))
    try:
        cmd = [npm, "install", "--no-save", "--no-audit", "--no-fund", "--no-package-lock", "--loglevel=error",
               "--prefix", str(tmp)] + [f"{k}@{v}" for k, v in JSPSYCH_PACKAGES.items()]
        try:
            with _exec_quietly():
                res = subprocess.run(cmd, capture_output=True, text=True, timeout=600, cwd=tmp)
        except (OSError, subprocess.TimeoutExpired) as e:
            raise InputError("npm", "a working `npm install` (npm registry reachable at build time)", str(e)) from None
        if res.returncode != 0:
            tail = "\n".join((res.stderr or res.stdout).strip().splitlines()[-6:])
            raise InputError("npm", "a working `npm install` of " + " ".join(cmd[-len(JSPSYCH_PACKAGES):])
                             + " (npm registry reachable at build time; or --jspsych DIR)", tail)
        check_jspsych(tmp, field="npm install")
        if entry.exists():  # an incomplete or other-version entry: replace it
            shutil.rmtree(entry, ignore_errors=True)
        try:
            os.replace(tmp, entry)
        except OSError:
            pass  # another build put a copy there meanwhile; it is checked below
        return check_jspsych(entry, field="cache")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


# ---- the design -------------------------------------------------------------------------------------------

def _slug(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "_", name).strip("._") or "scenario"


def person_labels(scenario, viewpoint: int) -> list[str]:
    """Button labels for the seated observers, as the viewpoint observer would name them.

    The viewpoint is "Me"; every other observer is named by their bearing from the viewpoint's heading at
    t = 0: within 20° "The person in front of me", up to 160° "… on my left" / "… on my right", else
    "… behind me". Equal labels get " (1)", " (2)", … from left to right.

    Returns:
        One label per observer, in the scenario's order.
    """
    obs = scenario.observers_at(0.0)
    me = obs[viewpoint]
    h = np.array([math.cos(me.heading), math.sin(me.heading)])
    labels, angles = [], []
    for i, o in enumerate(obs):
        if i == viewpoint:
            labels.append("Me")
            angles.append(0.0)
            continue
        d = np.asarray(o.xy, dtype=float) - np.asarray(me.xy, dtype=float)
        a = math.degrees(math.atan2(h[0] * d[1] - h[1] * d[0], h @ d))   # > 0: to the left
        angles.append(a)
        side = ("in front of me" if abs(a) <= 20 else "on my left" if 20 < a < 160 else
                "on my right" if -160 < a < -20 else "behind me")
        labels.append(f"The person {side}")
    for lab in set(labels):
        idx = [i for i, x in enumerate(labels) if x == lab]
        if len(idx) > 1:
            for k, i in enumerate(sorted(idx, key=lambda i: -angles[i]), start=1):
                labels[i] = f"{lab} ({k})"
    return labels


def assign_conditions(planners, scenarios, trials: int, seed: int) -> list[dict]:
    """The counterbalanced list of conditions; participant slot n gets entry ``n % len``.

    Args:
        planners: Planner names (between subjects).
        scenarios: Scenario keys; each condition shows ``trials`` distinct ones in some order.
        trials: Trials per participant.
        seed: Seed of the shuffles.

    Returns:
        ``[{"planner", "trials": [scenario, …]}]``: block j holds each planner once (in a shuffled order)
        with that planner's j-th order of scenarios (each planner's orders shuffled separately).
    """
    rng = np.random.default_rng(seed)
    n_orders = math.perm(len(scenarios), trials)
    if n_orders <= MAX_ORDERS:
        orders = [list(p) for p in itertools.permutations(scenarios, trials)]
    else:
        seen: set = set()
        orders = []
        while len(orders) < MAX_ORDERS:
            o = tuple(rng.choice(len(scenarios), size=trials, replace=False).tolist())
            if o not in seen:
                seen.add(o)
                orders.append([scenarios[i] for i in o])
    per = {p: [orders[i] for i in rng.permutation(len(orders))] for p in planners}
    out = []
    for j in range(len(orders)):
        for i in rng.permutation(len(planners)):
            out.append({"planner": planners[i], "trials": per[planners[i]][j]})
    return out


@dataclasses.dataclass
class _Cell:
    """The stimuli of one scenario × planner: the three cut GIFs and their manifest."""

    gifs: list[Path]
    manifest: dict
    from_pct: list[float]


def _find_cell(d: Path, scn_name: str, planner: str) -> _Cell:
    """Read ``d/stimuli.json`` (scenario × planner) and its three cut GIFs, or raise naming the file."""
    how = (f"the stimuli of scenario {scn_name!r} × planner {planner!r} (`legibot study render {scn_name} "
           f"--planner {planner} --viewpoint V --out {d}`)")
    man_path = d / "stimuli.json"
    if not man_path.is_file():
        raise InputError(str(man_path), how, "missing")
    try:
        man = json.loads(man_path.read_text(encoding="utf-8"))
        videos = list(man["videos"])
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise InputError(str(man_path), "a stimuli.json as `legibot study render` writes it", str(e)) from None
    if man.get("scenario") not in (None, scn_name):
        raise InputError(str(man_path), f"stimuli of scenario {scn_name!r}", man.get("scenario"))
    gifs, from_pct = [], []
    for k in (1, 2, 3):
        hit = [v for v in videos if isinstance(v, dict) and str(v.get("file", "")).startswith(f"observer_cut{k}_")]
        if not hit:
            raise InputError(str(man_path), f"a video observer_cut{k}_*.gif (partial {k}) in {how}", "none listed")
        f = d / str(hit[0]["file"])
        if not f.is_file():
            raise InputError(str(f), how, "missing")
        gifs.append(f)
        from_pct.append(float(hit[0].get("from_pct", 0.0)))
    for key in ("viewpoint", "fps"):
        if key not in man:
            raise InputError(str(man_path), f"a {key!r} entry", "missing")
    return _Cell(gifs, man, from_pct)


# ---- media -------------------------------------------------------------------------------------------------

def gif_frames(path) -> list[np.ndarray]:
    """All frames of a GIF as ``(H, W, 3)`` uint8 RGB."""
    from PIL import Image, ImageSequence

    with Image.open(path) as im:
        return [np.asarray(f.convert("RGB")) for f in ImageSequence.Iterator(im)]


def write_mp4(path, frames, fps: float) -> None:
    """Write RGB frames as an H.264 MP4 (yuv420p, faststart) with imageio-ffmpeg's bundled ffmpeg.

    Odd widths or heights are padded by one pixel (edge colour), as yuv420p needs even sizes.

    Raises:
        InputError: imageio-ffmpeg is not installed, or ffmpeg failed.
    """
    try:
        import imageio_ffmpeg
    except ImportError:
        raise InputError("imageio-ffmpeg", "the imageio-ffmpeg package for MP4 stimuli "
                         "(pip install 'legibot-jax[study]')", "not installed") from None
    if not frames:
        raise InputError("frames", "at least one frame", 0)
    h, w = frames[0].shape[:2]
    ph, pw = h % 2, w % 2
    try:
        with _exec_quietly():
            writer = imageio_ffmpeg.write_frames(
                str(path), (w + pw, h + ph), fps=float(fps), codec="libx264", macro_block_size=1, quality=None,
                ffmpeg_log_level="error", output_params=["-crf", "20", "-preset", "medium", "-movflags",
                                                         "+faststart", "-profile:v", "high"])
            writer.send(None)
        for f in frames:
            if ph or pw:
                f = np.pad(f, ((0, ph), (0, pw), (0, 0)), mode="edge")
            writer.send(np.ascontiguousarray(f, dtype=np.uint8).tobytes())
        writer.close()
    except (OSError, RuntimeError) as e:
        raise InputError(str(path), "an MP4 written by ffmpeg (imageio-ffmpeg)", str(e)) from None


# ---- the build ---------------------------------------------------------------------------------------------

def _check_out(out: Path, force: bool) -> None:
    if out.exists() or out.is_symlink():
        if not out.is_dir():
            raise InputError("--out", "a new or empty folder", f"{out} is not a folder")
        if any(out.iterdir()) and not force:
            raise InputError("--out", "a new or empty folder (or --force to replace it)",
                             f"{out} is not empty")
    for q in out.parents:
        if q.exists():
            if not q.is_dir():
                raise InputError("--out", "a folder path", f"{q} is not a folder")
            break


def _trajectory(scenario, planner: str):
    return sim.simulate(scenario, planner=planner).trajectory


def build_study(scenarios, out, *, planners=("legible", "baseline"), trials: int | None = None,
                completion_url: str | None = None, seed: int = 0, stimuli=None, force: bool = False,
                jspsych=None, viewpoint=None, fps: float = 10.0, width: int = 400, height: int = 240,
                jatos: bool = False, title: str = "Robot study", log=None) -> dict:
    """Build the study site.

    Args:
        scenarios: Scenario names or ``.toml`` paths (or loaded scenarios); each needs ≥ 2 observers.
        out: The site folder (new or empty, or replaced with ``force``).
        planners: Planner names (between subjects), from :data:`PLANNERS`.
        trials: Trials per participant (distinct scenarios); default ``min(2, len(scenarios))``.
        completion_url: Where the "Finish" button sends the participant (e.g. Prolific's completion link).
        seed: Seed of the counterbalancing.
        stimuli: A folder ``DIR/<scenario>/<planner>/`` of ``legibot study render`` outputs to take instead
            of rendering.
        force: Replace a non-empty ``out``.
        jspsych: A ``node_modules`` folder with the pinned packages; default: fetch with npm into the cache.
        viewpoint: Observer (index or name) whose eyes the clips show when rendering; default the first
            observer of each scenario (one fixed seat, so the target is not always "Me").
        fps, width, height: Rendering (frames/s, px).
        jatos: Load ``jatos.js`` and submit the CSV to JATOS at the end.
        title: The page title.
        log: ``callable(str)`` for progress lines.

    Returns:
        The build manifest (``study.json`` in the site).

    Raises:
        InputError: a scenario without (enough) observers, an unknown planner, a missing stimuli cell, a
            non-empty ``out`` without ``force``, missing npm, bad options. Nothing is left behind.
    """
    log = log or (lambda s: None)
    out = Path(out)
    # ---- validate everything first ----
    if isinstance(planners, str):
        planners = [p.strip() for p in planners.split(",")]
    planners = [str(p).strip().lower() for p in planners]
    if not planners or any(p not in PLANNERS for p in planners):
        bad = [p for p in planners if p not in PLANNERS] or planners
        raise InputError("--planners", f"a comma-separated list of {', '.join(PLANNERS)}", ",".join(bad))
    if len(set(planners)) != len(planners):
        raise InputError("--planners", "each planner once", ",".join(planners))
    if not scenarios:
        raise InputError("scenario", "at least one scenario", 0)
    scns = [s if isinstance(s, Scenario) else load_scenario(s) for s in scenarios]
    names = [s.name for s in scns]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise InputError("scenario", "each scenario once", dup)
    slugs = [_slug(n) for n in names]
    if len(set(slugs)) != len(slugs):
        raise InputError("scenario", "scenario names that stay distinct as folder names", names)
    for s in scns:
        if len(s.observers) < 2:
            raise InputError(f"scenario {s.name!r}", "at least two seated observers (the people a participant "
                             "chooses between)", len(s.observers), source=s.source or None)
    if trials is None:
        trials = min(2, len(scns))
    if isinstance(trials, bool) or not isinstance(trials, int) or not 1 <= trials <= len(scns):
        raise InputError("--trials", f"an integer in [1, {len(scns)}] (each trial shows a different scenario)",
                         trials)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise InputError("--seed", "a non-negative integer", seed)
    if completion_url is not None and not re.match(r"^https?://[^\s\"'<>]+$", completion_url):
        raise InputError("--completion-url", "an http(s) URL without spaces or quotes", completion_url)
    _check_out(out, force)
    cells: dict[tuple[str, str], _Cell] = {}
    if stimuli is not None:
        root = Path(stimuli)
        if not root.is_dir():
            raise InputError("--stimuli", "a folder DIR/<scenario>/<planner>/ of `legibot study render` outputs",
                             str(root))
        for s in scns:
            for p in planners:
                cells[s.name, p] = _find_cell(root / s.name / p, s.name, p)
        for s in scns:
            vps = {cells[s.name, p].manifest["viewpoint"] for p in planners}
            if len(vps) > 1:
                raise InputError(f"--stimuli {root / s.name}", "one viewpoint for all planners of a scenario",
                                 sorted(map(str, vps)))
            vp = observer_index(s, next(iter(vps)))
            if viewpoint is not None and observer_index(s, viewpoint) != vp:
                raise InputError("--viewpoint", f"the stimuli's viewpoint {s.observers[vp].name!r} (or leave it out "
                                 "with --stimuli)", viewpoint, source=str(root / s.name))
    else:
        check_fps(fps)
        if not (isinstance(width, int) and isinstance(height, int) and 16 <= width <= 4096 and 16 <= height <= 4096):
            raise InputError("--width/--height", "sizes in [16, 4096] px", (width, height))
        for s in scns:
            observer_index(s, 0 if viewpoint is None else viewpoint)
    node_modules = check_jspsych(jspsych, exact=False) if jspsych is not None else fetch_jspsych()

    # ---- build in a temporary folder beside out ----
    site_dir = Path(os.path.abspath(out))   # normalised: "site/", "." and "a/../site" all have a name
    parent = site_dir.parent
    missing = [q for q in (parent, *parent.parents) if not q.exists()]
    parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{site_dir.name}.build-", dir=parent))
    done = False
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o777 & ~umask)  # mkdtemp's 0700 would hide the site from a web server's user
    try:
        lib = tmp / "lib"
        lib.mkdir()
        versions, notes = {}, []
        for name, files in _LIB_FILES.items():
            for src, dst in files.items():
                shutil.copyfile(node_modules / name / src, lib / dst)
            versions[name] = _package_version(node_modules, name)
            try:
                lic = json.loads((node_modules / name / "package.json").read_text(encoding="utf-8")).get("license")
            except (OSError, ValueError):
                lic = None
            notes.append(f"{name} {versions[name]} (npm), license {lic or 'see the package'}: "
                         + ", ".join(files.values()))
        (lib / "PACKAGES.txt").write_text("Copied from npm by `legibot study build`; jsPsych is by de Leeuw, "
                                          "Gilbert & Luchterhandt (2023), https://www.jspsych.org\n"
                                          + "\n".join(notes) + "\n", encoding="utf-8")
        scen_cfg = {}
        for s, slug in zip(scns, slugs):
            for p in planners:
                d = tmp / "stimuli" / slug / p
                if stimuli is None:
                    log(f"simulating {s.name} with the {p} planner")
                    traj = _trajectory(s, p)
                    log(f"rendering {s.name} / {p}")
                    render_study_stimuli(s, traj, 0 if viewpoint is None else viewpoint, d, fps=fps, width=width,
                                         height=height, birdseye=False)
                    cells[s.name, p] = _find_cell(d, s.name, p)
                else:
                    d.mkdir(parents=True)
                    src = cells[s.name, p]
                    shutil.copyfile(src.gifs[0].parent / "stimuli.json", d / "stimuli.json")
                    for g in src.gifs:
                        shutil.copyfile(g, d / g.name)
            vp = observer_index(s, cells[s.name, planners[0]].manifest["viewpoint"])
            labels = person_labels(s, vp)
            target = s.target_observer_index
            order = sorted((i for i in range(len(labels)) if i != vp),
                           key=lambda i: -_bearing(s, vp, i)) + [vp]
            scen_cfg[slug] = {"scenario": s.name, "arrangement": s.target_goal.name,
                              "choices": [{"label": labels[i], "observer": s.observers[i].name} for i in order],
                              "target_observer": s.observers[target].name, "viewpoint": s.observers[vp].name,
                              "clips": {}}
            for p in planners:
                cell = cells[s.name, p]
                d = tmp / "stimuli" / slug / p
                clips, n_frames = [], 0
                fps_c = float(cell.manifest["fps"])
                for k, g in enumerate(cell.gifs, start=1):
                    frames = gif_frames(d / g.name)
                    n_frames += len(frames)
                    mp4 = (d / g.name).with_suffix(".mp4")
                    write_mp4(mp4, frames, fps_c)
                    if k == 1:
                        from PIL import Image

                        Image.fromarray(frames[0]).save(d / "still.png")
                    rel = f"stimuli/{slug}/{p}/"
                    clips.append({"partial": k, "mp4": rel + mp4.name, "gif": rel + g.name,
                                  "duration_ms": int(round(1000 * len(frames) / fps_c)),
                                  "from_pct": cell.from_pct[k - 1]})
                log(f"stimuli {s.name} / {p}: 3 clips, {n_frames} frames, MP4 + GIF")
                scen_cfg[slug]["clips"][p] = {"still": f"stimuli/{slug}/{p}/still.png", "partials": clips}
        if all(c["viewpoint"] == c["target_observer"] for c in scen_cfg.values()):
            log("note: every scenario's clips are seen from its target's own seat, so 'Me' is always the right "
                "answer; render them from one fixed seat (--viewpoint) instead")
        conditions = assign_conditions(planners, slugs, trials, seed)
        cumulative = all(c["from_pct"] == 0 for sc in scen_cfg.values() for cl in sc["clips"].values()
                         for c in cl["partials"])
        config = {"title": title, "question": QUESTION, "planners": planners, "trials": trials, "seed": seed,
                  "completion_url": completion_url, "jatos": bool(jatos), "cumulative": cumulative,
                  "columns": ["participant", "planner", "scenario", "arrangement", "partial", "answer"],
                  "scenarios": scen_cfg, "conditions": conditions}
        (tmp / "config.js").write_text("// Written by `legibot study build`; the design and the stimuli.\n"
                                       "window.LEGIBOT_STUDY = " + json.dumps(config, indent=1) + ";\n",
                                       encoding="utf-8")
        tpl = resources.files("legibot_jax.evaluation") / "study_site_static"
        for name in _TEMPLATES:
            text = (tpl / name).read_text(encoding="utf-8")
            if name == "index.html":
                text = text.replace("{{TITLE}}", _html_escape(title)).replace(
                    "{{JATOS}}", '<script src="jatos.js"></script>' if jatos else "")
            (tmp / name).write_text(text, encoding="utf-8")
        (tmp / "hooks.js").write_text((tpl / ("hooks_jatos.js" if jatos else "hooks.js")).read_text(encoding="utf-8"),
                                      encoding="utf-8")
        manifest = {"scenarios": names, "planners": planners, "trials": trials, "seed": seed,
                    "completion_url": completion_url, "jatos": bool(jatos), "n_conditions": len(conditions),
                    "packages": versions, "stimuli": str(stimuli) if stimuli is not None else "rendered"}
        (tmp / "study.json").write_text(json.dumps(manifest, indent=1) + "\n", encoding="utf-8")
        # ---- swap into place ----
        old = None
        if site_dir.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{site_dir.name}.old-", dir=parent))
            os.replace(site_dir, old / "site")
        os.replace(tmp, site_dir)
        done = True
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
        log(f"wrote {out}/ ({len(conditions)} conditions)")
        return manifest
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
        if not done:
            for q in missing:           # folders this build created above out, deepest first
                with contextlib.suppress(OSError):
                    q.rmdir()


def _bearing(scenario, viewpoint: int, i: int) -> float:
    obs = scenario.observers_at(0.0)
    me, o = obs[viewpoint], obs[i]
    h = np.array([math.cos(me.heading), math.sin(me.heading)])
    d = np.asarray(o.xy, dtype=float) - np.asarray(me.xy, dtype=float)
    return math.degrees(math.atan2(h[0] * d[1] - h[1] * d[0], h @ d))


def _html_escape(s: str) -> str:
    return s.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;").replace('"', "&quot;")
