"""Tests of voxbench.sim.sensors: presets, beam tables, validation."""

import math

import numpy as np
import pytest

from voxbench.sim.sensors import LIDAR_PRESETS, LidarModel


def test_presets_have_their_lasers_angles_columns_and_ranges():
    expect = {
        # name: (lasers, top deg, bottom deg, columns, hz, max range m)
        "hdl64e": (64, 2.0, -24.8, 2048, 10.0, 120.0),
        "vlp16": (16, 15.0, -15.0, 1800, 10.0, 100.0),
        "os1-128": (128, 22.5, -22.5, 1024, 10.0, 120.0),
        "paper-matlab": (101, 10.0, -30.0, 1800, 10.0, 100.0),
    }
    assert set(LIDAR_PRESETS) == set(expect)
    for name, (n, top, bottom, cols, hz, rmax) in expect.items():
        m = LidarModel.preset(name)
        assert m.name == name
        assert m.n_lasers == n and m.elevations_rad.shape == (n,)
        assert np.rad2deg(m.elevations_rad[0]) == pytest.approx(top)
        assert np.rad2deg(m.elevations_rad[-1]) == pytest.approx(bottom)
        assert np.all(np.diff(m.elevations_rad) < 0), "rings go from the top laser down"
        assert m.columns_per_turn == cols and m.rotation_hz == hz and m.max_range_m == rmax
        assert m.sweep_time_s == pytest.approx(1 / hz)
        assert m.range_bias_m.shape == (n,) and m.azimuth_offsets_rad.shape == (n,)


def test_vlp16_lasers_are_two_degrees_apart():
    m = LidarModel.preset("vlp16")
    np.testing.assert_allclose(np.rad2deg(np.diff(m.elevations_rad)), -2.0, atol=1e-12)
    assert 360.0 / m.columns_per_turn == pytest.approx(0.2)


def test_paper_matlab_matches_the_papers_simulator():
    m = LidarModel.preset("paper-matlab")
    np.testing.assert_allclose(np.rad2deg(np.diff(m.elevations_rad)), -0.4, atol=1e-12)
    assert 360.0 / m.columns_per_turn == pytest.approx(0.2)
    assert m.range_noise_m == 0.01 and m.range_noise_per_m == 0 and m.range_noise_incidence_m == 0
    assert m.mount_height_m == 1.72 and m.max_range_m == 100.0
    assert m.dropout_prob == m.dropout_range_coef == m.dropout_incidence_coef == 0


def test_os1_columns_can_be_2048_and_hdl64e_has_two_blocks():
    assert LidarModel.preset("os1-128", columns_per_turn=2048).columns_per_turn == 2048
    el = np.rad2deg(LidarModel.preset("hdl64e").elevations_rad)
    np.testing.assert_allclose(np.diff(el[:32]), -(2.0 + 8.33) / 31, atol=1e-9)  # upper block, ~1/3 deg
    np.testing.assert_allclose(np.diff(el[32:]), -(24.8 - 8.83) / 31, atol=1e-9)  # lower block, ~1/2 deg


def test_beam_directions_are_unit_and_point_at_their_elevation_and_azimuth():
    m = LidarModel(
        elevations_rad=np.deg2rad([10.0, 0.0, -20.0]),
        columns_per_turn=8,
        start_azimuth_rad=0.0,
        azimuth_offsets_rad=np.deg2rad([0.0, 1.0, -1.0]),
    )
    d = m.beam_directions()
    assert d.shape == (8, 3, 3) and d.dtype == np.float32
    np.testing.assert_allclose(np.linalg.norm(d, axis=-1), 1.0, atol=1e-6)
    np.testing.assert_allclose(np.arcsin(d[..., 2]), np.broadcast_to(m.elevations_rad, (8, 3)), atol=1e-6)
    # clockwise from azimuth 0: column 2 of 8 looks at -90 deg (the right, -y)
    np.testing.assert_allclose(m.column_azimuths_rad()[:3], np.deg2rad([0.0, -45.0, -90.0]), atol=1e-12)
    np.testing.assert_allclose(d[2, 0], [0.0, -math.cos(np.deg2rad(10)), math.sin(np.deg2rad(10))], atol=1e-6)
    az = np.arctan2(d[..., 1], d[..., 0])
    np.testing.assert_allclose(az, m.beam_azimuths_rad(), atol=1e-6)
    np.testing.assert_allclose(m.beam_azimuths_rad()[0], np.deg2rad([0.0, 1.0, -1.0]), atol=1e-6)
    np.testing.assert_allclose(m.column_times_s(2.0)[[0, 4]], [2.0, 2.0 + 4 / 8 / 10.0])


def test_subrays_fill_the_divergence_cone_around_the_beam_axis():
    m = LidarModel(elevations_rad=np.deg2rad([5.0, -5.0]), columns_per_turn=16, subrays=7, beam_divergence_rad=0.01)
    sub = m.subray_directions().reshape(16, 2, 7, 3)
    axis = m.beam_directions()
    np.testing.assert_allclose(sub[:, :, 0], axis, atol=1e-7)  # sub-ray 0 is the axis
    sub, axis = sub.astype(np.float64), np.broadcast_to(axis[:, :, None].astype(np.float64), sub.shape)
    ang = np.arctan2(np.linalg.norm(np.cross(sub, axis), axis=-1), np.einsum("clkj,clkj->clk", sub, axis))
    assert ang.max() <= 0.005 + 1e-6  # inside the cone of half angle divergence / 2
    assert ang[..., -1].min() == pytest.approx(0.005, abs=2e-5)  # the last one on its rim


@pytest.mark.parametrize(
    "changes, field",
    [
        ({"elevations_rad": []}, "elevations_rad"),
        ({"elevations_rad": [[0.1, 0.2]]}, "elevations_rad"),
        ({"elevations_rad": [2.0]}, "elevations_rad"),
        ({"columns_per_turn": 0}, "columns_per_turn"),
        ({"columns_per_turn": 10.5}, "columns_per_turn"),
        ({"rotation_hz": 0.0}, "rotation_hz"),
        ({"min_range_m": -1.0}, "min_range_m"),
        ({"max_range_m": 0.2, "min_range_m": 0.5}, "max_range_m"),
        ({"range_noise_m": -0.01}, "range_noise_m"),
        ({"range_noise_per_m": float("nan")}, "range_noise_per_m"),
        ({"range_bias_m": [0.0, 0.1]}, "range_bias_m"),
        ({"azimuth_offsets_rad": [0.1, 0.2]}, "azimuth_offsets_rad"),
        ({"dropout_prob": 1.5}, "dropout_prob"),
        ({"dropout_incidence_coef": -0.1}, "dropout_incidence_coef"),
        ({"subrays": 0}, "subrays"),
        ({"beam_divergence_rad": 1.0}, "beam_divergence_rad"),
        ({"return_mode": "loudest"}, "return_mode"),
        ({"rotation_hz": "fast"}, "rotation_hz"),
    ],
)
def test_bad_fields_raise_errors_naming_the_field(changes, field):
    kw = {"elevations_rad": np.deg2rad([1.0, 0.0, -1.0]), "columns_per_turn": 100, "name": "bad"}
    kw.update(changes)
    with pytest.raises(ValueError, match=f"'{field}'") as e:
        LidarModel(**kw)
    assert "'bad'" in str(e.value)


def test_unknown_preset_names_the_known_ones():
    with pytest.raises(ValueError, match="hdl64e"):
        LidarModel.preset("hdl32")


def test_replace_validates_and_to_dict_round_trips():
    m = LidarModel.preset("vlp16", range_noise_m=0.0)
    assert m.range_noise_m == 0.0 and m.name == "vlp16"
    with pytest.raises(ValueError, match="'subrays'"):
        m.replace(subrays=-2)
    again = LidarModel.from_dict(m.to_dict())
    for k, v in m.to_dict().items():
        np.testing.assert_array_equal(np.asarray(getattr(again, k)), np.asarray(v))
    with pytest.raises(ValueError, match="wobble"):
        LidarModel.from_dict({**m.to_dict(), "wobble": 1})
