"""The committed Foxglove layouts are the generated ones; their panels read the view's channels."""

import json
import re
from pathlib import Path

import pytest
from tactile_tools.layout import FILES

from tactile_tools import live_view_core as core

FOLDER = Path(__file__).resolve().parents[2] / 'tactile_ws' / 'foxglove'


@pytest.mark.parametrize('name', sorted(FILES))
def test_committed_layouts_are_the_generated_ones(name):
    assert (FOLDER / name).read_text() == FILES[name](), (
        'regenerate them: python -m tactile_tools.layout tactile_ws/foxglove'
    )


@pytest.mark.parametrize('name', sorted(FILES))
def test_every_panel_reads_a_channel_of_the_live_view(name):
    text = (FOLDER / name).read_text()
    topics = set(re.findall(r'"(/(?:tactip|view)/[a-z_/]+)', text))
    assert topics <= set(core.CHANNELS), topics - set(core.CHANNELS)
    shown = {t for t in core.CHANNELS if any(t in topic for topic in topics)}
    assert shown == set(core.CHANNELS)  # and every channel has its panel


def test_the_mosaic_layout_places_every_panel_once():
    layout = json.loads((FOLDER / 'layout_lichtblick.json').read_text())
    config = layout['configById']

    def placed(node):
        if isinstance(node, str):
            tabs = config[node].get('tabs', [])
            return [node] + [p for tab in tabs for p in placed(tab['layout'])]
        assert 0 < node['splitPercentage'] < 100 and node['direction'] in ('row', 'column')
        return placed(node['first']) + placed(node['second'])

    ids = placed(layout['layout'])
    assert sorted(ids) == sorted(config)
    kinds = {key.split('!')[0] for key in ids}
    assert kinds == {'Image', '3D', 'Plot', 'Table', 'RawMessages', 'Tab'}
    image = next(c for k, c in config.items() if k.startswith('Image'))
    assert image['imageMode']['imageTopic'] == '/tactip/image_raw'
    assert image['imageMode']['annotations'] == {'/view/markers': {'visible': True}}
    assert image['foxglovePanelTitle'] == 'camera and marker field'


def test_the_foxglove_layout_is_the_sdk_format():
    layout = json.loads((FOLDER / 'layout.json').read_text())
    assert layout['version'] == 1 and layout['content']['type'] == 'split'
    panels = set(re.findall(r'"panelType": "(\w+)"', json.dumps(layout, indent=1)))
    assert panels == {'Image', 'ThreeDee', 'Plot', 'Table', 'RawMessages'}
