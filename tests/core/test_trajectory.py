import numpy as np
import pytest

from wildbench.core.errors import InputError
from wildbench.core.trajectory import Trajectory, associate, parse_tum, read_tum, write_tum


def test_tum_roundtrip(tmp_path):
    rng = np.random.default_rng(0)
    from scipy.spatial.transform import Rotation

    traj = Trajectory(timestamps=np.arange(10) * 0.1, R=Rotation.random(10, random_state=0).as_matrix(),
                      t=rng.normal(size=(10, 3)))
    write_tum(tmp_path / "t.txt", traj)
    back = read_tum(tmp_path / "t.txt")
    np.testing.assert_allclose(back.R, traj.R, atol=1e-12)
    np.testing.assert_allclose(back.t, traj.t, atol=1e-12)
    np.testing.assert_allclose(back.timestamps, traj.timestamps)


@pytest.mark.parametrize("text, message", [
    ("", "no poses"),
    ("0 1 2 3 0 0 0 1\n1 1 2 3 0 0 0\n", "line 2"),
    ("0 1 2 x 0 0 0 1\n", "not a number"),
    ("0 1 2 3 0 0 0 2\n", "quaternion norm"),
    ("0 1 2 nan 0 0 0 1\n", "NaN"),
    ("1 1 2 3 0 0 0 1\n0 1 2 3 0 0 0 1\n", "increasing"),
])
def test_tum_errors_name_the_file(text, message):
    with pytest.raises(InputError, match=message) as info:
        parse_tum(text, "gt.txt")
    assert "gt.txt" in str(info.value)


def test_associate_nearest_within_tolerance():
    ref = np.array([0.0, 1.0, 2.0, 3.0])
    est = np.array([0.004, 1.5, 2.009, 2.011, 5.0])
    i_ref, i_est = associate(ref, est, 0.01)
    assert i_ref.tolist() == [0, 2]
    assert i_est.tolist() == [0, 2]
