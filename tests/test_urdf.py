"""The URDF: generated from the parameters, shipped, loaded, user-supplied, malformed."""

from pathlib import Path

import numpy as np
import pytest

from cubex_pin.errors import ModelError
from cubex_pin.params import CubeParams
from cubex_pin.pinocchio_model import PinocchioCube
from cubex_pin.urdf import shipped_urdf_path, urdf_string


def test_checked_in_urdf_equals_generator():
    repo_file = Path(__file__).resolve().parent.parent / "urdf" / "cubex.urdf"
    assert repo_file.read_text() == urdf_string(CubeParams()), (
        "urdf/cubex.urdf is stale: regenerate with python -m cubex_pin.urdf > urdf/cubex.urdf")


def test_shipped_urdf_is_found_and_loads():
    path = shipped_urdf_path()
    assert path.is_file()
    cube = PinocchioCube(urdf_path=path)
    assert (cube.nq, cube.nv) == (10, 6)
    ref = PinocchioCube(CubeParams())
    q = ref.q_from_euler([0.3, 0.9, 0.7])
    np.testing.assert_allclose(cube.mass_matrix(q), ref.mass_matrix(q), rtol=0, atol=1e-16)


def test_edge_model_has_one_wheel():
    cube = PinocchioCube(system="edge")
    assert (cube.nq, cube.nv) == (3, 2)
    np.testing.assert_array_equal(cube.model.gravity.linear, [0.0, 0.0, -9.81])


def test_user_urdf_of_same_structure(tmp_path):
    p = CubeParams(m_w=0.3, mu=0.8)
    f = tmp_path / "mine.urdf"
    f.write_text(urdf_string(p))
    cube = PinocchioCube(p, urdf_path=f)
    assert cube.total_mass() == pytest.approx(p.m_total, rel=1e-14)


@pytest.mark.parametrize("mutate, match", [
    (lambda t: t[: len(t) // 2], "malformed XML"),
    (lambda t: t.replace('axis xyz="0 1 0"', 'axis xyz="0 0 1"'), "wheel_2_joint axis"),
    (lambda t: t.replace('name="wheel_3"', 'name="rotor_3"'), "links"),
    (lambda t: t.replace('type="continuous"', 'type="prismatic"', 1), "expected 'continuous'"),
    (lambda t: t.replace('<mass value="0.273"/>', '<mass value="-1"/>', 1), "mass -1.0"),
])
def test_malformed_urdf_gets_clear_error(tmp_path, mutate, match):
    f = tmp_path / "bad.urdf"
    f.write_text(mutate(urdf_string()))
    with pytest.raises(ModelError, match=match):
        PinocchioCube(urdf_path=f)


def test_missing_urdf(tmp_path):
    with pytest.raises(ModelError, match="cannot read URDF"):
        PinocchioCube(urdf_path=tmp_path / "none.urdf")


def test_unknown_system():
    with pytest.raises(ModelError, match="system = 'face'"):
        PinocchioCube(system="face")
