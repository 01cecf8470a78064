"""Bad input that the driver and the API took silently or explained the wrong way (issue 20,
item 7): double-dash words, ``-name=value``, the q-hat broadcast, the scene list, a radius
in the wrong unit, an API keyword typo, the source of a renamed PETSc option.

Each check asserts the exit code (2: bad input, one line) and that the message names the
parameter or option and gives the hint.  Refusals are checked to come before the set-up
(the driver with its set-up replaced by a marker), so each case costs a start-up only.
"""

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import h5py
import pytest

from mpdem_petsc.scene.schema import PARAMS
from mpdem_petsc.scene.files import SCENE_NAMES
from mpdem_petsc.errors import SceneError
from mpdem_petsc.scene.resolve import resolve

import mpdem_petsc

ROOT = Path(mpdem_petsc.__file__).resolve().parent.parent  # the tree under test (its docs, presets)
ENV = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1")
ENV.pop("PETSC_OPTIONS", None)

# the driver with the set-up replaced by a marker (exit 99): a refusal must come before it
from probes import _PROBE  # noqa: E402


def cli(*args, env=None, probe=True):
    cmd = [sys.executable, "-c", _PROBE, *args] if probe else [sys.executable, "-m", "mpdem_petsc", *args]
    return subprocess.run(cmd, capture_output=True, text=True, env=env or ENV, timeout=180)


def refused(p, *words):
    """Exit 2, one line on stderr, no traceback, every one of ``words`` in it."""
    assert p.returncode == 2, (p.returncode, p.stderr, p.stdout)
    assert "Traceback" not in p.stderr and p.stderr.count("\n") == 1, p.stderr
    for w in words:
        assert w in p.stderr, (w, p.stderr)
    return p.stderr


# ---------------------------------------------------------------- bullet 3: double-dash words
@pytest.mark.parametrize("args, word, hint", [
    (["--scene", "beam"], "'--scene'", "did you mean -scene?"),
    (["-scene", "beam", "--Fx", "1"], "'--Fx'", "did you mean -Fx?"),
    (["-scene", "beam", "--elemnts", "4"], "'--elemnts'", "did you mean -elements?"),
    (["-scene", "beam", "--snes_monitor"], "'--snes_monitor'", "did you mean -snes_monitor?"),
])
def test_double_dash_word_is_stray_with_hint(args, word, hint):
    """``--scene beam`` ran fig9 and ``--Fx 1`` was ignored (exit 0): a double-dash word is
    a stray word, exit 2 before the set-up, with the one-dash spelling as the hint."""
    refused(cli(*args), word, hint, "one dash")


def test_double_dash_word_in_petsc_options_environment():
    """PETSc stores ``--scene`` from PETSC_OPTIONS under a name no lookup finds: ignored."""
    refused(cli(env=dict(ENV, PETSC_OPTIONS="--scene beam")), "PETSC_OPTIONS", "'--scene'",
            "did you mean -scene?")


@pytest.mark.parametrize("args, words", [
    (["-scene", "fig13", "-qhat", "0", "0", "0.9"], ["'0'", "did you mean -qhat 0,0,0.9?"]),
    (["fig12"], ["'fig12'", "did you mean -scene fig12?"]),
])
def test_stray_words_of_the_same_family_get_a_hint(args, words):
    """The same family found by the fuzz: a triple typed as three words, a scene name
    without -scene (refused before, with no hint)."""
    refused(cli(*args), *words)


# ---------------------------------------------------------------- bullet 4: per-component broadcast
def test_one_number_for_a_triple_is_documented_and_recorded():
    """``-qhat 0.5`` is (0.5, 0.5, 0.5): the decision is to keep that broadcast and say so
    (-help, the range in every message, the resolved scene), for every per-component
    parameter (qhat, qbar)."""
    triples = [k for k, p in PARAMS.items() if p.kind == "triple"]
    assert set(triples) == {"qhat", "qbar"}
    for k in triples:
        assert "or one for all three" in PARAMS[k].describe_range(), k
    assert resolve("fig9", {"qhat": "0.5", "qbar": "2"})["qhat"] == (0.5, 0.5, 0.5)
    assert resolve("fig9", {"qbar": 2.0})["qbar"] == (2.0, 2.0, 2.0)
    with pytest.raises(SceneError, match=r"qhat = '0.5,0.2' cannot be read; allowed: .*or one for all three"):
        resolve("fig9", {"qhat": "0.5,0.2"})
    p = cli("-scene", "fig9", "-qhat", "0.5", "-print_scene")
    assert p.returncode == 0, p.stderr
    assert re.search(r"^qhat = \[0\.5, 0\.5, 0\.5\]$", p.stdout, re.M), p.stdout
    p = cli("-scene", "fig9", "-help", probe=False)
    line = next(ln for ln in p.stdout.splitlines() if ln.lstrip().startswith("-qhat "))
    assert "or one for all three" in line, line


# ---------------------------------------------------------------- bullet 5: the scene list
def _readme_scenes():
    text = (ROOT / "docs" / "guide" / "driver.md").read_text(encoding="utf-8")
    driver = text
    para = driver[driver.index("\nScenes:"):driver.index("Default: `fig9`")]
    return set(re.findall(r"`([a-z][a-z0-9_]*)`", para))


def test_scene_list_is_the_presets_everywhere():
    """-help and the guide listed every scene but `scene.wave`: the list is read from the
    presets folder, -help prints it, and the list in docs/guide/driver.md and its `-scene nope` row must
    equal it."""
    presets = {f.stem for f in (ROOT / "mpdem_petsc" / "scene" / "presets").glob("*.toml")}
    assert set(SCENE_NAMES) == presets
    assert _readme_scenes() == presets, _readme_scenes() ^ presets
    p = cli("-scene", "beam", "-help", probe=False)
    assert p.returncode == 0, p.stderr
    listed = set(re.findall(r"^  ([a-z][a-z0-9_]*)\s{2,}\S", p.stdout.split("scenes (")[1], re.M))
    assert listed == presets, listed ^ presets
    with pytest.raises(SceneError) as exc:
        resolve("nope")
    readme = (ROOT / "docs" / "guide" / "errors.md").read_text(encoding="utf-8")
    row = re.search(r"^\| `-scene nope` \| 2 \| error: (.*) \|$", readme, re.M).group(1)
    assert row == str(exc.value)
    with pytest.raises(SceneError, match=r"unknown scene 'fgi9' \(did you mean 'fig9'\?\)"):
        resolve("fgi9")


# ---------------------------------------------------------------- bullet 6: radius against element length
def test_radius_in_the_wrong_unit_names_de_radius():
    """``-de_radius 5`` (5 mm typed as 5, the unit is m) failed in the L2 projection's rank
    check (`LayoutError`, no parameter named): before the set-up it names de_radius and
    its allowed range for the mesh.  The bound is the projection's own: 3 distinct
    centroids 2R apart fit an element of length h only if 2·2R <= h."""
    with pytest.raises(SceneError, match=r"^de_radius = 5 m: .*allowed: de_radius <= 0\.01 m"):
        resolve("fig9", {"de_radius": 5})
    refused(cli("-scene", "fig9", "-de_radius", "5"), "de_radius = 5 m", "allowed: de_radius <= 0.01 m",
            "lengths in metres")
    # at the bound: fig9's h = 4 cm holds 3 centroids 2 cm apart (R = 1 cm), 1.01 cm is refused
    h = 0.2 / 5
    assert resolve("fig9", {"de_radius": h / 4, "elements": 5, "mesh_end": 0.2, "particles": 11})
    with pytest.raises(SceneError, match=r"^de_radius = 0\.0101 m"):
        resolve("fig9", {"de_radius": 0.0101, "elements": 5, "mesh_end": 0.2, "particles": 11})
    # a mesh made too fine names elements, not the radius the user did not touch
    refused(cli("-scene", "fig12", "-elements", "40"), "elements = 40", "allowed: elements <= 8")


# ---------------------------------------------------------------- bullet 7: -name=value and API keywords
@pytest.mark.parametrize("args, words", [
    (["-scene", "fig9", "-qhat=0.5,0.5,0.5"], ["-qhat=0.5,0.5,0.5", "did you mean -qhat 0.5,0.5,0.5?"]),
    (["-scene", "fig9", "-snes_type=newtonls"], ["-snes_type=newtonls", "did you mean -snes_type newtonls?"]),
    (["-scene", "fig9", "-elemnts=4"], ["-elemnts=4", "did you mean -elements 4?"]),
])
def test_assignment_form_is_refused_with_hint(args, words):
    refused(cli(*args), *words)


def test_assignment_form_in_petsc_options_environment():
    env = dict(ENV, PETSC_OPTIONS="-snes_rtol=1e-9")
    refused(cli("-scene", "fig9", env=env), "-snes_rtol=1e-9", "did you mean -snes_rtol 1e-9?")


def test_api_keyword_typo_names_nearest():
    """``solve("fig9", elemnts=4)`` said "unknown parameter" with no hint: it names the
    keyword and the nearest valid one."""
    from mpdem_petsc import solve

    with pytest.raises(SceneError, match=r"unknown parameter 'elemnts' for scene 'fig9'.*did you mean 'elements'\?"):
        solve("fig9", elemnts=4)
    with pytest.raises(SceneError, match=r"unknown parameter 'qhta'.*did you mean 'qhat'\?"):
        resolve("fig12", {"qhta": 0.5}, where="argument")


# ---------------------------------------------------------------- bullet 8: the source of -ts_dt
_DYN = ["-scene", "string", "-particles", "3", "-dynamics", "-preload", "-Fy", "0", "-load_steps", "1",
        "-pulse", "u", "-pulse_amplitude", "1e-4", "-ts_max_steps", "2", "-quiet"]


def _sources(path):
    with h5py.File(path) as h:
        return json.loads(h.attrs["parameters"])["petsc_options"]


@pytest.mark.parametrize("where", ["command line", "environment PETSC_OPTIONS", "scene file"])
def test_renamed_option_keeps_its_source(tmp_path, where):
    """PETSc renames -ts_dt to -ts_time_step in the database (a deprecated name); the
    results file recorded it as "PETSc options file".  It keeps its true source."""
    out = tmp_path / "d.h5"
    args, env = list(_DYN) + ["-output", str(out)], dict(ENV)
    if where == "command line":
        args += ["-ts_dt", "2e-7"]
    elif where == "environment PETSC_OPTIONS":
        env["PETSC_OPTIONS"] = "-ts_dt 2e-7"
    else:
        f = tmp_path / "s.toml"
        f.write_text('model = "string"\n[petsc]\nts_dt = 2e-7\n')
        args = ["-scene_file", str(f)] + args[2:]
    p = cli(*args, env=env, probe=False)
    assert p.returncode == 0, p.stderr
    rec = _sources(out)
    assert rec["ts_time_step"]["source"] == f"{where} (as -ts_dt)", rec
    assert float(rec["ts_time_step"]["value"]) == 2e-7 and rec["ts_time_step"]["used"]


def test_renamed_option_keeps_its_source_in_the_api():
    """The API's record lost -ts_dt altogether (the given name gone, the new one in no
    source): it is recorded under the new name, source "argument (as -ts_dt)"."""
    import warnings

    from mpdem_petsc import solve

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = solve("string", particles=3, dynamics=True, preload=True, Fy=0.0, load_steps=1, pulse="u",
                    pulse_amplitude=1e-4, quiet=True, petsc={"ts_dt": 2e-7, "ts_max_steps": 2})
    from petsc4py import PETSc

    opts = PETSc.Options()  # (PETSc's renamed copy outlives the simulation's own clean-up)
    for k in [k for k in opts.getAll() if k.startswith("mpdem_") and k.endswith("ts_time_step")]:
        opts.delValue(k)
    assert res.error is None
    rec = res.parameters["petsc_options"]
    assert rec["ts_time_step"]["source"] == "argument (as -ts_dt)", rec
    assert float(rec["ts_time_step"]["value"]) == 2e-7 and rec["ts_time_step"]["used"]


# ---------------------------------------------------------------- the fuzz's findings (same families)
@pytest.mark.parametrize("scene, over, words", [
    ("fig8", {"mesh_end": 1e-320}, "allowed: an element length >= 1e-09 m"),   # was: a NaN residual, exit 3
    ("fig9", {"Fx": 1e-320}, "Fx = 9.99989e-321 N is a subnormal number"),      # was: an infinite residual
    ("fig9", {"qbar": 1e-320}, "qbar = 1e-320 is out of range"),                 # was: a failed LU, exit 3
    ("fig9", {"de_B": 1e-320}, "de_B = 1e-320 is out of range"),                 # was: a failed LU, exit 3
    ("wave", {"de_radius": 1e-200}, "de_radius = 1e-200 is out of range"),       # was: ZeroDivisionError
    ("wave", {"de_rho": 1e-300}, "de_rho = 1e-300 is out of range"),             # was: "cannot convert NaN"
    ("wave", {"Fx": 1e-320}, "the wave scene needs an axial preload"),           # was: ZeroDivisionError
])
def test_fuzzed_bad_values_name_the_parameter(scene, over, words):
    with pytest.raises(SceneError, match=re.escape(words)):
        resolve(scene, over)


def test_fuzzed_tracebacks_now_resolve():
    """`-scene window -dynamics` ended in a traceback (the packet's default place read keys
    the window scene has not): a quarter along its open DE window, 20 spheres of 1 cm.
    `-scene wave -pulse_width 5` blamed pulse_center, which nobody gave: the automatic string
    leaves 4 sigma on either side of the packet."""
    p = resolve("window", {"dynamics": True, "preload": True, "pulse": "u"})
    assert p["pulse_center"] == pytest.approx(0.25 * 20 * 0.01)
    p = resolve("wave", {"pulse_width": 5.0})
    assert p["pulse_center"] - 4 * 5.0 >= 0.0 and p["pulse_center"] + 4 * 5.0 <= p["mesh_start"]
    assert resolve("wave")["particles"] == 400  # (the preset unchanged)
