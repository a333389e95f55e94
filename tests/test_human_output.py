"""What a command prints without --json: tables where the result is one, short lines
otherwise; --json and result.json keep everything."""

from __future__ import annotations

import json

from harwing_jax.edges.cli.human import human

from helpers import harwing


def _vary_result():
    return {
        "preset": "p", "control": "none", "keys": ["wing.mass", "wing.bending_stiffness"],
        "values": {"wing.mass": [45.0, 60.0], "wing.bending_stiffness": [3e4, 6e4, 9e4]},
        "shape": [2, 3],
        "flutter_speed_m_s": [7.43444357, 10.5, 12.0, 7.09, 10.04, None],
        "flutter_frequency_hz": [0.46, 0.65, 0.7, 0.43, 0.62, None],
        "divergence_speed_m_s": [None] * 6,
        "found": [True] * 5 + [False],
        "reason": ["found"] * 5 + ["no crossing"],
    }  # fmt: skip


def test_a_vary_grid_is_a_table_one_member_a_row_the_first_key_slowest():
    lines = human("flutter", _vary_result()).splitlines()
    rows = lines[lines.index(next(x for x in lines if x.startswith("---"))) + 1 :]
    assert len(rows) == 6
    assert rows[0].split()[:3] == ["45", "30000", "7.43444"]
    assert rows[1].split()[:2] == ["45", "60000"]
    assert rows[3].split()[:2] == ["60", "30000"]
    assert rows[5].split()[2] == "-" and rows[5].endswith("no crossing")
    assert max(map(len, lines)) < 120


def test_a_map_of_several_schemes_gives_a_table_for_each():
    def one(name, boundaries):
        return {
            "control": name, "amplitudes_deg": [1.0, 10.0], "boundary_m_s": boundaries,
            "reason": ["decaying at every speed mapped" if b is None else "found"
                       for b in boundaries],
            "runs": 30,
        }  # fmt: skip

    result = {
        "preset": "p", "initial_condition": "the eigenvector", "linear_flutter_m_s": {},
        "maps": [one("clipped", [None, 20.73]), one("mr-off", [27.81, 14.95]),
                 one("mr-on", [None, 22.11])],
    }  # fmt: skip
    text = human("stability-map", result)
    for name in ("clipped (30 runs)", "mr-off (30 runs)", "mr-on (30 runs)"):
        assert name in text
    assert "20.73" in text and "14.95" in text and "22.11" in text
    assert max(map(len, text.splitlines())) < 120


def test_long_lists_are_summarised_for_a_person_and_kept_in_json():
    text = human("sweep", {"speeds_m_s": [float(u) for u in range(300)], "n": 3})
    assert "[300 values: 0 ... 299]" in text
    assert len(text) < 200


def test_the_command_line_prints_the_table_and_json_keeps_every_member():
    args = ["flutter", "--vary", "wing.mass", "45", "60", "3"]
    table = harwing(*args)
    assert table.code == 0, table
    assert "flutter (m/s)" in table.out and len(table.out.splitlines()) == 5 + 3
    whole = harwing(*args, "--json")
    assert len(json.loads(whole.out)["flutter_speed_m_s"]) == 3
