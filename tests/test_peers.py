"""Tests of voxbench.scan.peers: small_gicp GICP / VGICP and KISS-ICP on synthetic clouds whose poses are known."""

from __future__ import annotations

import copy
import sys

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from voxbench.scan import peers

_PACKAGE = {"small_gicp-gicp": "small_gicp", "small_gicp-vgicp": "small_gicp", "kiss-icp": "kiss_icp"}


def _need(method: str) -> None:
    pytest.importorskip(_PACKAGE[method])  # a guard only: CI installs the peers extra


def pose(rotvec_deg=(0.0, 0.0, 0.0), translation=(0.0, 0.0, 0.0)) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(np.deg2rad(rotvec_deg)).as_matrix()
    T[:3, 3] = translation
    return T


def structured_cloud(rng: np.random.Generator, n: int = 8000) -> np.ndarray:
    """(~n, 3) points on a 40 m square ground, three walls facing x, y and a diagonal, and two boxes."""
    u = rng.uniform(0.0, 1.0, (n, 2))
    k = n // 8
    ground = np.c_[-20 + 40 * u[: n // 2], np.zeros(n // 2)]
    wall_x = np.c_[np.full(k, 15.0), -15 + 30 * u[:k, 0], 5 * u[:k, 1]]
    wall_y = np.c_[-15 + 30 * u[k : 2 * k, 0], np.full(k, 12.0), 4 * u[k : 2 * k, 1]]
    along = np.array([np.cos(0.7), np.sin(0.7)])
    wall_d = np.c_[np.array([-10.0, -10.0]) + np.outer(12 * u[2 * k : 3 * k, 0], along), 3 * u[2 * k : 3 * k, 1]]
    boxes = []
    for centre, size in (((5.0, -4.0, 1.0), (2.0, 3.0, 2.0)), ((-6.0, 5.0, 1.5), (3.0, 2.0, 3.0))):
        b = rng.uniform(-0.5, 0.5, (n // 16, 3))
        b[np.arange(len(b)), rng.integers(0, 3, len(b))] = rng.choice([-0.5, 0.5], len(b))  # onto a face
        boxes.append(np.asarray(centre) + b * np.asarray(size))
    points = np.concatenate([ground, wall_x, wall_y, wall_d, *boxes])
    return points + 0.005 * rng.standard_normal(points.shape)


def in_frame(points_world: np.ndarray, T_world_sensor: np.ndarray) -> np.ndarray:
    """The points in the frame of a sensor at ``T_world_sensor``."""
    return (points_world - T_world_sensor[:3, 3]) @ T_world_sensor[:3, :3]


def errors(T_est: np.ndarray, T_true: np.ndarray) -> tuple[float, float]:
    """Translation error (m) and rotation error (deg) of one pose."""
    dR = T_est[:3, :3] @ T_true[:3, :3].T
    return float(np.linalg.norm(T_est[:3, 3] - T_true[:3, 3])), float(np.rad2deg(Rotation.from_matrix(dR).magnitude()))


T_TRUE = pose((0.5, -0.3, 3.0), (1.2, 0.3, 0.05))  # the new sensor in the keyframe frame
T_PERTURBATION = pose((0.1, 0.1, 0.5), (0.2, -0.2, 0.05))  # of the size of the recipes' initial error


@pytest.fixture(scope="module")
def pair():
    points_ref = structured_cloud(np.random.default_rng(0))
    return points_ref, in_frame(points_ref, T_TRUE)


@pytest.mark.parametrize("method", peers.METHODS)
def test_register_pair_recovers_a_known_rigid_motion_from_a_perturbed_start(method, pair):
    _need(method)
    points_ref, points_new = pair
    result = peers.register_pair(method, points_ref, points_new, T_TRUE @ T_PERTURBATION)
    e_t, e_r = errors(result.T, T_TRUE)
    assert e_t < 0.01 and e_r < 0.05
    # T maps the new scan onto the keyframe: each placed point lands on its keyframe twin
    placed = points_new @ result.T[:3, :3].T + result.T[:3, 3]
    assert np.abs(placed - points_ref).max() < 0.02
    assert result.ms > 0
    if method.startswith("small_gicp"):
        assert result.converged is True and result.iterations >= 1
    else:
        assert result.converged is None and result.iterations is None  # KISS-ICP reports neither


@pytest.mark.parametrize("method", peers.METHODS)
def test_register_pair_starts_from_T_init(method, pair):
    """With one iteration allowed, the answer stays where T_init puts it."""
    _need(method)
    points_ref, points_new = pair
    settings = copy.deepcopy(peers.load_settings())
    settings["small_gicp"]["max_iterations"] = 1
    settings["kiss_icp"]["registration"]["max_num_iterations"] = 1
    from_truth = peers.register_pair(method, points_ref, points_new, T_TRUE, settings)
    from_identity = peers.register_pair(method, points_ref, points_new, np.eye(4), settings)
    assert errors(from_truth.T, T_TRUE)[0] < 0.01
    assert errors(from_identity.T, T_TRUE)[0] > 0.05


def test_register_pairs_shares_small_gicps_preprocessing_and_equals_separate_calls(pair):
    """GICP and VGICP preprocess both scans once between them: the poses are those of separate calls, bit for bit."""
    methods = [m for m in peers.METHODS if peers.available(m)]
    if not methods:
        pytest.skip("no peer installed")
    points_ref, points_new = pair
    T_init = T_TRUE @ T_PERTURBATION
    together = peers.register_pairs(methods, points_ref, points_new, T_init)
    assert list(together) == methods
    for method in methods:
        alone = peers.register_pair(method, points_ref, points_new, T_init)
        assert np.array_equal(together[method].T, alone.T), method
        assert (together[method].converged, together[method].iterations) == (alone.converged, alone.iterations)
        assert together[method].ms > 0
    with pytest.raises(ValueError, match="gicp"):
        peers.register_pairs(["gicp"], points_ref, points_new, T_init)


def sequence_poses(n_scans: int, step_m: float = 0.6, yaw_deg: float = 1.0) -> list[np.ndarray]:
    """Sensor poses (4, 4) of a constant-velocity drive: step_m forward (and a tenth sideways), yaw_deg per scan."""
    return [pose((0.0, 0.0, yaw_deg * k), (step_m * k, 0.1 * step_m * k, 0.0)) for k in range(n_scans)]


@pytest.mark.parametrize("method", peers.METHODS)
def test_odometry_recovers_the_poses_of_a_sequence(method):
    _need(method)
    world = structured_cloud(np.random.default_rng(1))
    truth = sequence_poses(5)
    scans = [in_frame(world, T) for T in truth]
    estimate = peers.odometry(method, scans)
    assert len(estimate) == len(scans)
    np.testing.assert_allclose(estimate[0], np.eye(4), atol=1e-9)
    for T_est, T_true in zip(estimate, truth):
        e_t, e_r = errors(T_est, T_true)
        assert e_t < 0.01 and e_r < 0.05


def test_kiss_odometry_deskews_and_returns_poses_at_each_scans_first_firing_time():
    """Sweeps fired while driving: return j of scan k fires at k + s_j (s in [0, 1) by azimuth)
    and is reported in the sensor frame of its firing time; the true pose of scan k is at time k."""
    _need("kiss-icp")
    world = structured_cloud(np.random.default_rng(2))
    step_m, yaw_deg, n_scans = 0.6, 1.0, 6
    s = (np.arctan2(world[:, 1], world[:, 0]) + np.pi) / (2 * np.pi)
    scans, times = [], []
    for k in range(n_scans):
        t = k + s
        R = Rotation.from_rotvec(np.c_[np.zeros((len(t), 2)), np.deg2rad(yaw_deg * t)]).as_matrix()
        position = np.c_[step_m * t, 0.1 * step_m * t, np.zeros(len(t))]
        scans.append(np.einsum("nji,nj->ni", R, world - position))  # R(t)^T (p - position(t))
        times.append(0.1 * t)  # seconds at 10 Hz: KISS-ICP normalises them within each scan
    truth = sequence_poses(n_scans, step_m, yaw_deg)
    estimate = peers.odometry("kiss-icp", scans, times=times, initial_motion=truth[1])
    for T_est, T_true in zip(estimate, truth):
        assert errors(T_est, T_true)[0] < 0.015  # a pose at the last firing time would be step_m off


def test_odometry_refuses_times_for_a_method_that_does_not_deskew():
    _need("small_gicp-gicp")
    scans = [structured_cloud(np.random.default_rng(3), 2000)] * 2
    with pytest.raises(ValueError, match="does not deskew"):
        peers.odometry("small_gicp-gicp", scans, times=[np.linspace(0, 0.1, len(p)) for p in scans])


@pytest.mark.parametrize(
    "method,modules", [("small_gicp-vgicp", ("small_gicp",)), ("kiss-icp", ("kiss_icp", "kiss_icp.kiss_icp"))]
)
def test_a_missing_package_is_reported_with_the_install_line(method, modules, monkeypatch):
    for name in modules:
        monkeypatch.setitem(sys.modules, name, None)  # makes `import name` fail
    assert not peers.available(method)
    assert 'pip install -e ".[peers]"' in peers.missing_message(method)
    with pytest.raises(peers.PeerNotInstalled, match=r"pip install -e \"\.\[peers\]\""):
        peers.register_pair(method, np.zeros((3, 3)), np.zeros((3, 3)), np.eye(4))
    monkeypatch.undo()
    if peers.available(method):
        assert peers.missing_message(method) is None


def test_unknown_method_is_named():
    with pytest.raises(ValueError, match="'gicp'.*small_gicp-gicp"):
        peers.register_pair("gicp", np.zeros((3, 3)), np.zeros((3, 3)), np.eye(4))


def test_shipped_settings_run_every_method_on_one_thread():
    assert peers.SETTINGS_PATH.parent.name == "scan" and peers.SETTINGS_PATH.is_file()
    settings = peers.load_settings()
    assert settings["threads"] == 1
    assert settings["small_gicp"]["vgicp"]["voxel_resolution_m"] > 0
    assert "fixed_threshold" not in settings["kiss_icp"]["adaptive_threshold"]  # adaptive by default


def test_settings_errors_name_the_file_and_the_field(tmp_path):
    text = peers.SETTINGS_PATH.read_text()
    cases = {
        "threads = 1": ("threads = 0", "threads must be > 0"),
        "num_neighbors = 10": ("num_neighbours = 10", "unknown field small_gicp.num_neighbours"),
        "voxel_resolution_m = 1.0": ("", "missing field small_gicp.vgicp.voxel_resolution_m"),
        "deskew = true": ("deskew = 1", "kiss_icp.data.deskew must be bool"),
        "max_points_per_voxel = 20": ("max_points_per_voxel = 2.5", "max_points_per_voxel must be int"),
    }
    for old, (new, message) in cases.items():
        path = tmp_path / "peers.toml"
        path.write_text(text.replace(old, new, 1))
        with pytest.raises(ValueError, match=message) as info:
            peers.load_settings(path)
        assert str(path) in str(info.value)
    with pytest.raises(FileNotFoundError, match="nowhere.toml"):
        peers.load_settings(tmp_path / "nowhere.toml")


def test_bad_arguments_are_named():
    _need("small_gicp-gicp")
    cloud = np.zeros((4, 3))
    with pytest.raises(ValueError, match="points_new must have shape"):
        peers.register_pair("small_gicp-gicp", cloud, np.zeros((4, 2)), np.eye(4))
    with pytest.raises(ValueError, match="T_init must be a rigid transform"):
        peers.register_pair("small_gicp-gicp", cloud, cloud, 2 * np.eye(4))
