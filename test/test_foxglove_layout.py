"""The committed Foxglove layout is the one the code builds, and it plots fields that exist."""

from pathlib import Path

from hopper_bag.layout import PHASE, PLOTS, layout_json
from hopper_bag.msgdef import msg_class
from hopper_bag.recording import DEFAULT_TOPICS

ROOT = Path(__file__).resolve().parents[1]


def test_the_committed_layout_is_the_built_one():
    committed = (ROOT / "docs" / "foxglove-layout.json").read_text()
    assert committed == layout_json(), \
        "regenerate: python -m hopper_bag.layout > docs/foxglove-layout.json"


def test_every_plotted_field_is_a_field_of_a_recorded_topic():
    types = dict(DEFAULT_TOPICS)
    paths = [p for _title, series in PLOTS for p, _label in series] + [PHASE[0]]
    for path in paths:
        topic, field = path.split(".")
        assert field in msg_class(types[topic]).get_fields_and_field_types(), path
    assert '"/hopper/markers"' in layout_json() and "/hopper/markers" in types
