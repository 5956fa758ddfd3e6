"""The committed Foxglove layout is the generated one; its panels read the view's channels."""

import json
import re
from pathlib import Path

from tactile_tools.layout import layout_json

from tactile_tools import live_view_core as core

LAYOUT = Path(__file__).resolve().parents[2] / 'tactile_ws' / 'foxglove' / 'layout.json'


def test_committed_layout_is_the_generated_one():
    assert LAYOUT.read_text() == layout_json(), (
        'regenerate it: python -m tactile_tools.layout tactile_ws/foxglove/layout.json'
    )


def test_every_panel_reads_a_channel_of_the_live_view():
    text = LAYOUT.read_text()
    layout = json.loads(text)
    assert layout['version'] == 1
    topics = set(re.findall(r'"(/(?:tactip|view)/[a-z_/]+)', text))
    assert topics <= set(core.CHANNELS), topics - set(core.CHANNELS)
    shown = {t for t in core.CHANNELS if any(t in topic for topic in topics)}
    assert shown == set(core.CHANNELS)  # and every channel has its panel
    panels = re.findall(r'"panelType": "(\w+)"', text)
    assert {'Image', 'ThreeDee', 'Plot', 'Table', 'RawMessages'} <= set(panels), panels
