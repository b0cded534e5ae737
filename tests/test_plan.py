"""`usvd plan`: routes round a charted obstacle, draws them, and says why when there is none."""

import json

from usvd.cli import main

CHART = """
....................
....................
.........#..........
.........#..........
.........#..........
.........#..........
.........#..........
.........#..........
....................
....................
"""


def test_plan_prints_a_route_round_the_wall_as_json(tmp_path, capsys):
    chart = tmp_path / "wall.txt"
    chart.write_text(CHART)
    png = tmp_path / "route.png"
    args = ["plan", str(chart), "--start", "2,5", "--goal", "17,5", "--safety", "1", "--json"]
    assert main([*args, "--png", str(png)]) == 0
    out = json.loads(capsys.readouterr().out.splitlines()[0])
    assert out["waypoints"][0] == [2.0, 5.0] and out["waypoints"][-1] == [17.0, 5.0]
    assert out["length_m"] > 15.0  # a straight line would cross the wall
    assert out["planner"] == "hybrid" and out["reason"] == "initial"
    assert out["counts"]["astar_calls"] == 1
    assert png.stat().st_size > 1000 and png.read_bytes()[:4] == b"\x89PNG"


def test_plan_with_the_astar_planner_names_it(tmp_path, capsys):
    chart = tmp_path / "wall.txt"
    chart.write_text(CHART)
    args = ["plan", str(chart), "--start", "2,5", "--goal", "17,5", "--safety", "1"]
    args += ["--planner", "astar"]
    assert main([*args, "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["planner"] == "astar"


def test_plan_on_an_obstacle_fails_with_the_reason(tmp_path, capsys):
    chart = tmp_path / "wall.txt"
    chart.write_text(CHART)
    assert main(["plan", str(chart), "--start", "2,5", "--goal", "9,5"]) == 1
    assert "on an obstacle" in capsys.readouterr().err


def test_plan_with_a_missing_chart_fails_cleanly(tmp_path, capsys):
    assert main(["plan", str(tmp_path / "nope.txt"), "--start", "0,0", "--goal", "1,1"]) == 1
    assert "no such file" in capsys.readouterr().err


def test_plan_without_clearance_is_the_papers_shortest_route(tmp_path, capsys):
    chart = tmp_path / "wall.txt"
    chart.write_text(("." * 20 + "\n") * 8 + CHART)  # open water north of the wall
    args = ["plan", str(chart), "--start", "2,5", "--goal", "17,5", "--safety", "1", "--json"]
    assert main(args) == 0
    kept = json.loads(capsys.readouterr().out)
    assert main([*args, "--clearance", "0"]) == 0
    paper = json.loads(capsys.readouterr().out)
    assert paper["length_m"] < kept["length_m"]
    # the wall's top edge is at y = 7.5: the paper's route passes it on the inflated boundary
    # (1 m, rounded up to whole cells), ours farther out
    assert max(y for _, y in paper["waypoints"]) == 9.0
    assert max(y for _, y in kept["waypoints"]) >= 11.0


def test_plan_with_a_negative_clearance_fails_cleanly(tmp_path, capsys):
    chart = tmp_path / "wall.txt"
    chart.write_text(CHART)
    args = ["plan", str(chart), "--start", "2,5", "--goal", "17,5", "--clearance", "-1"]
    assert main(args) == 1
    assert "non-negative" in capsys.readouterr().err


def test_plan_on_a_gis_lake_goes_round_its_islands(tmp_path, capsys):
    args = ["plan", "examples/lake.geojson", "--resolution", "4", "--json",
            "--start=-250,0", "--goal=200,-60", "--cache-dir", str(tmp_path)]  # fmt: skip
    assert main(args) == 0
    route = json.loads(capsys.readouterr().out)
    assert route["length_m"] > 450 and len(route["waypoints"]) >= 3  # not the straight line
    assert list(tmp_path.glob("chart-*.npz"))


def test_plan_on_a_broken_gis_chart_exits_1_naming_file_and_feature(tmp_path, capsys):
    bad = tmp_path / "lake.plan"
    bad.write_text('{"fileType": "Plan", "geoFence": {"polygons": [{"polygon": []}]}}')
    assert main(["plan", str(bad), "--start", "0,0", "--goal", "1,1"]) == 1
    err = capsys.readouterr().err
    assert err == f"usvd plan: {bad}: geoFence polygon 0: a polygon needs 3 or more points, has 0\n"
