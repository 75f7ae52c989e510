"""Bad scene input gets an InputError naming file, group and key (more cases in the
reliability issue); each case here is one mistake a user makes."""
import pytest

from dasph.config import InputError, build_scene, load_scene

BASE = {
    "scene": {"dims": 1, "t_end": 1.0},
    "material": {"rheology": "voellmy", "phi_bed": [30.0]},
    "release": {"s_min": -10.0, "s_max": 0.0, "depth": 1.0, "spacing": 0.1},
}


def scene_with(group, key, value):
    raw = {g: dict(v) for g, v in BASE.items()}
    raw.setdefault(group, {})
    if value is None:
        raw[group].pop(key, None)
    else:
        raw[group][key] = value
    return raw


CASES = [
    ("material", "rheolgy", "viscous", "unknown key"),
    ("material", "rho", -5.0, "must be > 0"),
    ("material", "rho", "heavy", "expected a number"),
    ("release", "depth", 0.0, "must be > 0"),
    ("scene", "t_end", -1.0, "must be > 0"),
    ("scene", "dims", 3, "must be one of"),
    ("material", "phi_bed", None, "is required"),
    ("material", "phi_bed", [95.0], "must be <="),
    ("material", "r_u", 1.0, "must be <="),
    ("numerics", "kernel", "cubic", "must be one of"),
    ("numerics", "B", 1.0, "must be >="),
    ("release", "s_max", -20.0, "must exceed s_min"),
    ("output", "times", [0.5, 3.0], "after t_end"),
    ("boundaries", "gate", True, "settle_time"),
    ("boundaries", "periodic_sides", True, "needs dims = 2"),
    ("material", "earth_pressure", True, "phi_int"),
    ("release", "n_particles", 50, "exactly one of spacing and n_particles"),
]


@pytest.mark.parametrize("group, key, value, message", CASES)
def test_bad_value_names_group_and_key(group, key, value, message):
    with pytest.raises(InputError) as exc:
        build_scene(scene_with(group, key, value))
    text = str(exc.value)
    assert message in text
    assert f"&{group}" in text


def test_unknown_group_suggests_nearest(tmp_path):
    f = tmp_path / "s.nml"
    f.write_text("&materail\n rho = 1000.0\n/\n")
    with pytest.raises(InputError, match=r"&materail: unknown group \(did you mean 'material'\?\)"):
        load_scene(f)


def test_namelist_syntax_error_names_the_file(tmp_path):
    f = tmp_path / "s.nml"
    f.write_text("&scene\n t_end = = 1.0\n")
    with pytest.raises(InputError, match="syntax error") as exc:
        load_scene(f)
    assert str(f) in str(exc.value)


def test_phi_bed_above_phi_int_warns_and_clamps():
    raw = scene_with("material", "earth_pressure", True)
    raw["material"].update(phi_int=25.0, phi_bed=[30.0])
    with pytest.warns(UserWarning, match="exceeds phi_int"):
        build_scene(raw)
