"""Drive cycles: the shipped traces and loading (and rejecting) CSV files."""

from __future__ import annotations

import numpy as np
import pytest

from qpbtm import CycleError, DriveCycle, list_cycles, load_cycle

#: Official distances (km) and durations (s) of the shipped cycles.
OFFICIAL = {
    "udds": (11.99, 1369),
    "nycc": (1.90, 598),
    "hwfet": (16.51, 765),
    "us06": (12.89, 600),
    "wltc3b": (23.27, 1800),
}


def test_five_cycles_are_shipped():
    assert list_cycles() == list(OFFICIAL)


@pytest.mark.parametrize("name", list(OFFICIAL))
def test_shipped_cycle_distance_and_duration(name):
    cycle = load_cycle(name)
    distance_km, duration_s = OFFICIAL[name]
    assert cycle.distance_m / 1000.0 == pytest.approx(distance_km, rel=0.01)
    assert cycle.duration_s == duration_s
    np.testing.assert_array_equal(cycle.time_s, np.arange(duration_s + 1))
    assert cycle.speed_mps[0] == 0.0 and cycle.speed_mps[-1] == 0.0
    assert cycle.source


@pytest.mark.parametrize("alias", ["WLTC", "wltc_class3b", "wltc-3b", "UDDS"])
def test_names_are_case_and_separator_insensitive(alias):
    assert load_cycle(alias).name in ("wltc3b", "udds")


def test_cycle_arrays_are_read_only():
    cycle = load_cycle("nycc")
    with pytest.raises(ValueError):
        cycle.speed_mps[0] = 5.0


def _write(tmp_path, text, name="trip.csv"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_load_csv_with_time_s_speed_mps(tmp_path):
    path = _write(tmp_path, "# my trip\ntime_s,speed_mps\n0,0\n1,2.5\n2,4.0\n3,0\n")
    cycle = load_cycle(path)
    assert cycle.name == "trip"
    np.testing.assert_array_equal(cycle.speed_mps, [0.0, 2.5, 4.0, 0.0])
    assert cycle.distance_m == pytest.approx(1.25 + 3.25 + 2.0)


def test_load_fastsim_columns_and_ignore_extra_ones(tmp_path):
    text = "cycSecs,cycMps,cycGrade,cycRoadType\n0,0,0,0\n1,1.5,0,0\n2,3,0,0\n"
    np.testing.assert_array_equal(load_cycle(_write(tmp_path, text)).speed_mps, [0.0, 1.5, 3.0])


def test_half_second_grid_is_resampled_to_1_hz(tmp_path):
    # every 1 Hz instant is a sample of the 0.5 s grid, so resampling returns exactly those samples
    speeds = [0.0, 0.7, 1.1, 2.9, 3.0, 2.2, 0.4]
    rows = "".join(f"{0.5 * i},{v}\n" for i, v in enumerate(speeds))
    cycle = load_cycle(_write(tmp_path, "time_s,speed_mps\n" + rows))
    np.testing.assert_allclose(cycle.speed_mps, [0.0, 1.1, 3.0, 0.4], rtol=0, atol=1e-15)


def test_irregular_time_is_interpolated_linearly_and_shifted_to_zero(tmp_path):
    # samples at t = 100, 101.5, 103 s: the 1 Hz trace at 0..3 s interpolates between them
    cycle = load_cycle(_write(tmp_path, "time_s,speed_mps\n100,0\n101.5,3\n103,0\n"))
    np.testing.assert_allclose(cycle.speed_mps, [0.0, 2.0, 2.0, 0.0], rtol=0, atol=1e-12)
    assert cycle.duration_s == 3.0


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        ("time_s,speed_mps\n0,0\n2,1\n1,2\n", "t = 1.0 s follows t = 2.0 s"),
        ("time_s,speed_mps\n0,0\n1,1\n1,2\n", "t = 1.0 s follows t = 1.0 s"),
        ("time_s,speed_mps\n0,0\n1,nan\n2,0\n", "non-finite speed at sample 1"),
        ("time_s,speed_mps\n0,0\n1,-2.5\n2,0\n", "negative speed -2.5"),
        ("", "is empty"),
        ("# only a comment\n\n", "is empty"),
        ("time_s,speed_mps\n", "at least 2 samples"),
        ("seconds,mph\n0,0\n1,1\n", "expected 'time_s,speed_mps'"),
        ("time_s,speed_mps\n0,0\n1,fast\n", "cannot read"),
        ("time_s,speed_mps\n0,0\n0.5,1\n", "at least one 1 s step"),
    ],
)
def test_malformed_csv_raises_a_clear_cycle_error(tmp_path, text, fragment):
    with pytest.raises(CycleError, match=fragment):
        load_cycle(_write(tmp_path, text))


def test_unknown_name_lists_the_shipped_cycles():
    with pytest.raises(CycleError, match=r"unknown cycle 'ftp75'.*udds, nycc, hwfet, us06, wltc3b"):
        load_cycle("ftp75")


def test_missing_file_is_named(tmp_path):
    missing = tmp_path / "nowhere.csv"
    with pytest.raises(CycleError, match="nowhere.csv.*does not exist"):
        load_cycle(missing)


def test_drive_cycle_rejects_bad_speed_directly():
    with pytest.raises(CycleError, match="negative speed"):
        DriveCycle("bad", np.array([0.0, -1.0]))
