"""``harvestbot bench navigation`` runs and reports every figure (timings are not asserted)."""

import json

from harvestbot.cli import main


def test_bench_navigation_reports_route_tour_import_and_drive(capsys):
    assert main(["bench", "navigation", "--repeat", "1", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["route"]["farm_nodes"] == 10_002
    assert result["import"]["tmap2_nodes"] == 200 and result["import"]["tmap2_edges"] == 450
    assert result["tour"]["image_areas"] == 40
    assert (
        result["drive"]["odometer_m"] == result["drive"]["tour_m"]
        or abs(result["drive"]["odometer_m"] - result["drive"]["tour_m"]) < 0.1
    )
    for key in ("route", "tour", "import"):
        assert isinstance(result[key]["ok"], bool)
