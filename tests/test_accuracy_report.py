"""The accuracy report's B recall by the marker's apparent size."""
from vdock.config import Config
from vdock.sim.accuracy import Score, evaluate, recall_by_size


def test_each_visible_b_is_binned_by_its_border_length_and_wider_panel():
    sc = Score()
    sc.b_sizes = [(9.5, 2.0, False), (9.5, 2.5, True), (30.0, 40.0, True), (100.0, 13.0, True), (8.0, 0.0, False)]
    rows = recall_by_size([sc, Score(b_sizes=[(9.9, 1.0, True)])]).splitlines()
    assert rows[0].split()[-5:] == ["0-3", "3-6", "6-12", "12-24", ">=24"]
    assert rows[1].split()[:2] == ["8-12", "2/4"]  # dl 8-12 px, panel 0-3 px: 2 of 4 found
    assert rows[4].split()[0] == "24-48" and rows[4].split()[-1] == "1/1"
    assert rows[5].split()[0] == ">=48" and rows[5].split().count("1/1") == 1 and rows[5].split()[-1] == "-"


def test_the_evaluation_records_every_visible_b_with_its_truth():
    sc = evaluate(Config(), 40, 0)
    assert len(sc.b_sizes) == sc.b_visible > 0
    assert sum(found for _, _, found in sc.b_sizes) == sc.b_found
    assert all(dl >= 8.0 and wide >= 0.0 for dl, wide, _ in sc.b_sizes)
