"""Bad scene input stops before any work with an InputError naming the file, the group and
the key and saying what was expected; each case is one mistake a user makes.  Geometry
that only exists once the release is built (release files) is checked when the
Simulation is constructed, which `dasph check` does."""
import math

import numpy as np
import pytest

from dasph.cli import main
from dasph.config import InputError, build_scene, load_scene, min_B
from dasph.solver import Simulation
from dasph.terms import EarthPressure

BASE = {
    "scene": {"dims": 1, "t_end": 1.0},
    "material": {"rheology": "voellmy", "phi_bed": [30.0]},
    "topography": {"seg_length": [100.0], "seg_slope": [10.0], "s_start": -50.0},
    "release": {"s_min": -10.0, "s_max": 0.0, "depth": 1.0, "spacing": 0.1},
}
# a periodic channel 1 m wide with a storage box (back wall and gate) and a mouth at s = 5 m
CHANNEL = {
    "scene": {"dims": 2, "t_end": 1.0},
    "material": {"rheology": "frictionless"},
    "topography": {"seg_length": [100.0], "seg_slope": [10.0], "s_start": -50.0, "channel_end": 5.0,
                   "channel_width": 1.0},
    "release": {"s_min": -1.0, "s_max": 0.0, "y_min": -0.5, "y_max": 0.5, "depth": 0.5, "spacing": 0.05},
    "boundaries": {"periodic_sides": True, "back_wall": True, "gate": True, "settle_time": 0.1},
    "numerics": {"B": 4.0},
}


def scene_with(changes, base=BASE):
    """base with {(group, key): value} changed (None removes the key)."""
    raw = {g: dict(v) for g, v in base.items()}
    for (group, key), value in changes.items():
        raw.setdefault(group, {})
        if value is None:
            raw[group].pop(key, None)
        else:
            raw[group][key] = value
    return raw


# (changes, base, the group and key the message must name, what it must say)
CASES = {
    "misspelt key": ({("material", "rheolgy"): "viscous"}, BASE, "&material rheolgy",
                     "unknown key (did you mean 'rheology'?)"),
    "misspelt choice": ({("material", "rheology"): "voelmy"}, BASE, "&material rheology",
                        "did you mean 'voellmy'?"),
    "text for a number": ({("material", "rho"): "heavy"}, BASE, "&material rho", "expected a number"),
    "number for a logical": ({("boundaries", "back_wall"): 1.0}, BASE, "&boundaries back_wall",
                             "expected a logical"),
    "list for a scalar": ({("release", "depth"): [1.0, 2.0]}, BASE, "&release depth", "expected a number"),
    "negative density": ({("material", "rho"): -5.0}, BASE, "&material rho", "must be > 0"),
    "zero depth": ({("release", "depth"): 0.0}, BASE, "&release depth", "must be > 0"),
    "negative end time": ({("scene", "t_end"): -1.0}, BASE, "&scene t_end", "must be > 0"),
    "zero dt_max": ({("numerics", "dt_max"): 0.0}, BASE, "&numerics dt_max", "must be > 0"),
    "negative settle time": ({("boundaries", "settle_time"): -0.5}, BASE, "&boundaries settle_time",
                             "must be >= 0"),
    "zero settle energy": ({("boundaries", "settle_energy"): 0.0}, CHANNEL, "&boundaries settle_energy",
                           "must be > 0"),
    "settle energy above a half": ({("boundaries", "settle_energy"): 0.8}, CHANNEL, "&boundaries settle_energy",
                                   "must be <= 0.5"),
    "periodic_until without periodic sides": ({("boundaries", "periodic_until"): 10.0}, BASE,
                                              "&boundaries periodic_until", "needs periodic_sides"),
    "periodic_until upstream of the mouth": ({("boundaries", "periodic_until"): 2.0}, CHANNEL,
                                             "&boundaries periodic_until", "must be at least channel_end"),
    "periodic_until as text": ({("boundaries", "periodic_until"): "end"}, CHANNEL, "&boundaries periodic_until",
                               "expected a number"),
    "zero load window": ({("monitor", "load_window"): 0.0}, CHANNEL, "&monitor load_window", "must be > 0"),
    "load window shorter than the monitor interval": (
        {("monitor", "load_window"): 0.02, ("monitor", "every"): 0.05}, CHANNEL, "&monitor load_window",
        "at least the monitor interval"),
    "unknown free-field form": ({("monitor", "free_field_form"): "2d"}, CHANNEL, "&monitor free_field_form",
                                "must be one of"),
    "negative checkpoint interval": ({("output", "checkpoint_every"): -1.0}, BASE, "&output checkpoint_every",
                                     "must be >= 0"),
    "dims 3": ({("scene", "dims"): 3}, BASE, "&scene dims", "must be one of"),
    "voellmy without phi_bed": ({("material", "phi_bed"): None}, BASE, "&material phi_bed", "is required"),
    "viscous without mu": ({("material", "rheology"): "viscous"}, BASE, "&material mu", "is required"),
    "earth pressure without phi_int": ({("material", "earth_pressure"): True}, BASE, "&material phi_int",
                                       "is required"),
    "friction angle above 89": ({("material", "phi_bed"): [95.0]}, BASE, "&material phi_bed", "must be <= 89"),
    "negative friction angle": ({("material", "phi_bed"): [-5.0]}, BASE, "&material phi_bed", "must be >= 0"),
    "internal friction zero": ({("material", "earth_pressure"): True, ("material", "phi_int"): 0.0}, BASE,
                               "&material phi_int", "must be > 0"),
    "slope above 60": ({("topography", "seg_slope"): [70.0]}, BASE, "&topography seg_slope", "must be <= 60"),
    "r_u of 1": ({("material", "r_u"): 1.0}, BASE, "&material r_u", "must be <="),
    "unknown kernel": ({("numerics", "kernel"): "cubic"}, BASE, "&numerics kernel", "must be one of"),
    "unknown integrator": ({("numerics", "integrator"): "rk4"}, BASE, "&numerics integrator", "must be one of"),
    "unknown smoothing": ({("numerics", "smoothing"): "adaptive"}, BASE, "&numerics smoothing", "must be one of"),
    "B too small in 1-D": ({("numerics", "B"): 3.0}, BASE, "&numerics B", "must be >= 3.28 with 1-D poly6"),
    "B too small in 2-D": ({("numerics", "B"): 1.8}, CHANNEL, "&numerics B", "must be >= 1.95 with 2-D poly6"),
    "B_channel too small for the hand-over": (
        {("scene", "handover"): True, ("numerics", "B_channel"): 3.0}, CHANNEL, "&numerics B_channel",
        "quasi-2-D channel phase"),
    "2-D B too small for the free-field run": (
        {("numerics", "B"): 2.5, ("monitor", "barrier_lines"): [1.0], ("monitor", "free_field"): True},
        CHANNEL, "&numerics B", "free-field run"),
    "release box inverted": ({("release", "s_max"): -20.0}, BASE, "&release s_max", "must exceed s_min"),
    "release upstream of the bed": ({("release", "s_min"): -60.0}, BASE, "&release s_min",
                                    "upstream of the bed"),
    "release beyond the bed": ({("release", "s_max"): 60.0}, BASE, "&release s_max", "beyond the end of the bed"),
    "release wider than the periodic channel": ({("release", "y_max"): 0.8}, CHANNEL, "&release y_max",
                                                "inside the periodic channel"),
    "release past the channel mouth": ({("release", "s_max"): 6.0}, CHANNEL, "&release s_max",
                                       "inside the channel"),
    "storage narrower than the channel": ({("release", "y_min"): -0.25}, CHANNEL, "&release y_min",
                                          "full width"),
    "spacing and n_particles": ({("release", "n_particles"): 50}, BASE, "&release spacing",
                                "exactly one of spacing and n_particles"),
    "snapshot after t_end": ({("output", "times"): [0.5, 3.0]}, BASE, "&output times", "after t_end"),
    "gate without settle time": ({("boundaries", "gate"): True}, BASE, "&boundaries settle_time", "must be > 0"),
    "periodic sides in 1-D": ({("boundaries", "periodic_sides"): True}, BASE, "&boundaries periodic_sides",
                              "needs dims = 2"),
    "barrier line beyond the bed": ({("monitor", "barrier_lines"): [0.0, 45.2]}, CHANNEL,
                                    "&monitor barrier_lines", "beyond the end of the bed"),
    "barrier lines without a mouth": ({("monitor", "barrier_lines"): [1.0]}, BASE, "&monitor barrier_lines",
                                      "need a channel mouth"),
    "Froude region inverted": ({("monitor", "froude_s_min"): 4.0, ("monitor", "froude_s_max"): 2.0}, CHANNEL,
                               "&monitor froude_s_max", "must exceed froude_s_min"),
    "negative outline depth": ({("observations", "outline_depth"): -0.001}, BASE, "&observations outline_depth",
                               "must be >= 0"),
    "sensor off the bed": ({("output", "sensor_s"): [10.0, 80.0]}, BASE, "&output sensor_s", "off the bed"),
    "half a Froude region without a mouth": ({("monitor", "froude_s_min"): 4.0}, BASE, "&monitor froude_s_max",
                                             "is required with the other end"),
}


@pytest.mark.parametrize("case", list(CASES))
def test_bad_value_names_group_key_and_what_was_expected(case):
    changes, base, where, message = CASES[case]
    with pytest.raises(InputError) as exc:
        build_scene(scene_with(changes, base))
    text = str(exc.value)
    assert where in text and message in text, text


def test_minimum_B_keeps_a_particles_own_share_of_its_depth_at_most_a_third():
    """min_B against the compiled kernels: the depth of a particle on a regular lattice of
    unit spacing at B = min_B has its own contribution V W(0) = 1/3 of the lattice sum."""
    from dasph import _core, engine
    for kernel in ("poly6", "gaussian"):
        for dims in (1, 2):
            B = min_B(kernel, dims)
            w = np.zeros(1)
            _core.kernel_values(np.zeros(1), engine.KERNEL_CODES[kernel], dims, B, w, np.zeros(1), np.zeros(1))
            g = np.arange(-10, 11, dtype=float)
            x, y = (g, 0 * g) if dims == 1 else [a.ravel() for a in np.meshgrid(g, g)]
            r = np.hypot(x, y)
            wr = np.zeros(len(r))
            _core.kernel_values(r, engine.KERNEL_CODES[kernel], dims, B, wr, np.zeros(len(r)), np.zeros(len(r)))
            assert w[0] == pytest.approx(1 / 3 * wr.sum(), rel=0.03)  # the lattice sum is 1 within 3 %
            assert w[0] == pytest.approx(1 / 3, rel=1e-12)


def write(path, text):
    path.write_text(text)
    return path


def test_unknown_group_suggests_nearest(tmp_path):
    f = write(tmp_path / "s.nml", "&materail\n rho = 1000.0\n/\n")
    with pytest.raises(InputError, match=r"&materail: unknown group \(did you mean 'material'\?\)") as exc:
        load_scene(f)
    assert str(f) in str(exc.value)


def test_namelist_syntax_error_names_the_file(tmp_path):
    f = write(tmp_path / "s.nml", "&scene\n t_end = = 1.0\n")
    with pytest.raises(InputError, match="syntax error") as exc:
        load_scene(f)
    assert str(f) in str(exc.value)


def test_group_given_twice(tmp_path):
    f = write(tmp_path / "s.nml", "&scene\n t_end = 1.0\n/\n&scene\n t_end = 2.0\n/\n")
    with pytest.raises(InputError, match="&scene: group given more than once"):
        load_scene(f)


def test_unknown_key_on_the_command_line_names_set():
    from dasph.config import parse_override
    with pytest.raises(InputError, match="--set release.depth: expected group.key=value"):
        parse_override("release.depth")


def test_phi_bed_above_phi_int_warns_and_clamps():
    raw = scene_with({("material", "earth_pressure"): True, ("material", "phi_int"): 25.0})
    with pytest.warns(UserWarning, match=r"effective basal friction \[30.0\] deg exceeds phi_int = 25.0"):
        sc = build_scene(raw)
    ep = next(t for t in Simulation(sc).terms if isinstance(t, EarthPressure))
    assert ep.tan_b_zone[0] == pytest.approx(math.tan(math.radians(25.0)), rel=1e-14)


def release_file(tmp_path, rows, dims=1):
    head = "s,h" if dims == 1 else "s,y,h"
    write(tmp_path / "pile.csv", head + "\n" + "\n".join(",".join(f"{v:g}" for v in r) for r in rows) + "\n")
    base = BASE if dims == 1 else CHANNEL
    changes = {("release", "kind"): "file", ("release", "file"): "pile.csv", ("release", "spacing"): 0.1}
    return scene_with(changes, base)


FILE_CASES = {
    "negative depth": ([(0.05, 1.0), (0.15, -0.2)], 1, "&release file", "depth h must be >= 0"),
    "no volume": ([(0.05, 0.0), (0.15, 0.0)], 1, "&release file", "no row with h > 0"),
    "row off the lattice": ([(0.05, 1.0), (0.12, 1.0)], 1, "&release spacing", "off a lattice"),
    "repeated node": ([(0.05, 1.0), (0.05, 0.5)], 1, "&release file", "overlapping particles"),
    "off the bed": ([(-50.05, 1.0), (0.05, 1.0)], 1, "&release file", "off the bed"),
    "beyond the channel walls": ([(-0.05, 0.45, 0.3), (-0.05, 0.55, 0.3)], 2, "&release file",
                                 "beyond the periodic channel's walls"),
    "past the channel mouth": ([(4.95, 0.05, 0.3), (5.05, 0.05, 0.3)], 2, "&release file",
                               "past the channel mouth"),
}


@pytest.mark.parametrize("case", list(FILE_CASES))
def test_bad_release_file_is_caught_when_the_simulation_is_built(tmp_path, case):
    rows, dims, where, message = FILE_CASES[case]
    raw = release_file(tmp_path, rows, dims)
    if dims == 2:
        raw["boundaries"] = {"periodic_sides": True}
    with pytest.raises(InputError) as exc:
        Simulation(build_scene(raw, tmp_path / "scene.nml"))
    text = str(exc.value)
    assert str(tmp_path / "scene.nml") in text and where in text and message in text, text


def test_missing_release_file(tmp_path):
    with pytest.raises(InputError, match="&release file: release file .* does not exist"):
        build_scene(scene_with({("release", "kind"): "file", ("release", "file"): "nope.csv"}),
                    tmp_path / "scene.nml")


def namelist(raw) -> str:
    import f90nml
    return str(f90nml.Namelist({g: f90nml.Namelist(v) for g, v in raw.items()}))


@pytest.mark.parametrize("command", ["check", "run"])
def test_cli_exits_2_with_the_message_and_writes_nothing(tmp_path, capsys, command):
    f = write(tmp_path / "bad.nml", namelist(scene_with({("numerics", "B"): 2.0})))
    out = tmp_path / "out"
    extra = ["--out", str(out)] if command == "run" else []
    assert main([command, str(f), *extra]) == 2
    err = capsys.readouterr().err
    assert f"dasph: error: {f}: &numerics B: must be >= 3.28" in err and "Traceback" not in err
    assert not out.exists()


def test_cli_check_exits_2_for_a_release_file_off_the_bed(tmp_path, capsys):
    raw = release_file(tmp_path, [(60.05, 1.0)])
    f = write(tmp_path / "bad.nml", namelist(raw))
    assert main(["check", str(f)]) == 2
    assert "&release file: the release spans s = 60 .. 60.1 m, off the bed" in capsys.readouterr().err


def test_output_folder_that_cannot_be_written_exits_2(tmp_path, capsys):
    f = write(tmp_path / "ok.nml", namelist(scene_with({})))
    blocker = write(tmp_path / "file", "a file, not a folder")
    assert main(["run", str(f), "--out", str(blocker / "out"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "&output dir: cannot write the output folder" in err and str(blocker / "out") in err


def test_a_key_given_twice_in_a_group_is_an_error(tmp_path):
    """f90nml would keep the last value without a word."""
    f = tmp_path / "s.nml"
    f.write_text("&scene\n t_end = 1.0\n title = 'a = b' ! t_end = 3\n t_end = 2.0\n/\n&output\n dir = 'x'\n/\n")
    with pytest.raises(InputError, match=r"&scene t_end: is given twice \(lines 2 and 4\)"):
        load_scene(f)
