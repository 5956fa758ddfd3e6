"""The Foxglove layout of the live view, built with foxglove-sdk's layout types.

``python -m tactile_tools.layout FOLDER`` writes ``layout.json`` (Foxglove's current layout
format, the SDK's) and ``layout_lichtblick.json`` (the same panels in the older panel-mosaic
format that Lichtblick and Foxglove Studio 1.x import); the committed files in
``tactile_ws/foxglove/`` are this output, and a test keeps them equal.
Panels: the camera image with the marker field over it and the tracker's debug image; the 3D
scene; per quantity its mode, mean +- std and entropy over time and the latest mixture
density; the decisions and every node's health as tables.
"""

from __future__ import annotations

import json
import os
import sys

import foxglove.layouts as fl

from .live_view_core import DISPLAY_UNITS, QUANTITIES, WORK_FRAME


def _image(title: str, topic: str, annotations: dict | None = None) -> fl.ImagePanel:
    return fl.ImagePanel(
        title=title,
        config=fl.ImageConfig(
            image_mode=fl.ImageModeConfig(
                image_topic=topic,
                annotations={
                    t: fl.ImageAnnotationSettings(visible=True) for t in annotations or ()
                },
            )
        ),
    )


def _quantity_tab(quantity: str) -> fl.TabItem:
    unit = DISPLAY_UNITS[quantity][0]
    topic = f'/view/prediction/{quantity}'
    series = fl.PlotPanel(
        title=f'{quantity} per tap ({unit})',
        config=fl.PlotConfig(
            paths=[
                fl.PlotSeries(value=f'{topic}.mode', label='mode', color='#f5a623'),
                fl.PlotSeries(value=f'{topic}.mean', label='mean', color='#4a90e2'),
                fl.PlotSeries(
                    value=f'{topic}.mean_plus_std',
                    label='mean + std',
                    color='#4a90e2',
                    line_style='dashed',
                ),
                fl.PlotSeries(
                    value=f'{topic}.mean_minus_std',
                    label='mean - std',
                    color='#4a90e2',
                    line_style='dashed',
                ),
            ],
            y_axis_label=unit,
            show_legend=True,
        ),
    )
    density_topic = f'/view/density/{quantity}'
    density = fl.PlotPanel(
        title=f'latest {quantity} mixture density (1/{unit})',
        config=fl.PlotConfig(
            paths=[fl.PlotSeries(value=f'{density_topic}.density[:]', label='p(y)')],
            x_axis_val='currentCustom',
            x_axis_path=fl.PlotXAxisPath(value=f'{density_topic}.x[:]'),
            x_axis_label=unit,
        ),
    )
    return fl.TabItem(
        title=quantity,
        content=fl.SplitContainer(
            direction='column',
            items=[fl.SplitItem(content=series), fl.SplitItem(content=density)],
        ),
    )


def live_view_layout() -> fl.Layout:
    images = fl.SplitContainer(
        direction='column',
        items=[
            fl.SplitItem(
                proportion=3,
                content=_image('camera and marker field', '/tactip/image_raw', ['/view/markers']),
            ),
            fl.SplitItem(
                proportion=2, content=_image('tracker debug image', '/tactip/debug_image')
            ),
        ],
    )
    scene = fl.ThreeDeePanel(
        title='plate, tip, taps and estimated crest',
        config=fl.ThreeDeeConfig(
            fixed_frame=WORK_FRAME,
            follow_tf=WORK_FRAME,
            topics={'/view/scene': fl.BaseRendererSceneUpdateTopicSettings(visible=True)},
            camera_state=fl.ThreeDeeCameraState(
                distance=0.5, perspective=True, phi=50.0, target=(0.0, 0.0, 0.0)
            ),
        ),
    )
    entropy = fl.PlotPanel(
        title='entropy per tap (nats)',
        config=fl.PlotConfig(
            paths=[
                fl.PlotSeries(value=f'/view/prediction/{q}.entropy', label=q) for q in QUANTITIES
            ],
            show_legend=True,
        ),
    )
    tables = fl.TabContainer(
        tabs=[
            fl.TabItem(
                title='decisions',
                content=fl.RawMessagesPanel(
                    config=fl.RawMessagesConfig(topic_path='/view/decision', expansion='all')
                ),
            ),
            fl.TabItem(
                title='node health',
                content=fl.TablePanel(config=fl.TableConfig(topic_path='/view/health.nodes')),
            ),
        ]
    )
    middle = fl.SplitContainer(
        direction='column',
        items=[
            fl.SplitItem(proportion=3, content=scene),
            fl.SplitItem(proportion=2, content=tables),
        ],
    )
    predictions = fl.SplitContainer(
        direction='column',
        items=[
            fl.SplitItem(
                proportion=3,
                content=fl.TabContainer(tabs=[_quantity_tab(q) for q in QUANTITIES]),
            ),
            fl.SplitItem(proportion=1, content=entropy),
        ],
    )
    return fl.Layout(
        content=fl.SplitContainer(
            direction='row',
            items=[
                fl.SplitItem(proportion=1, content=images),
                fl.SplitItem(proportion=1, content=middle),
                fl.SplitItem(proportion=1, content=predictions),
            ],
        )
    )


def layout_json() -> str:
    """The layout as the committed file holds it: indented JSON with a final newline."""
    return _dump(json.loads(live_view_layout().to_json()))


#: Panel types whose name in the mosaic format differs from the SDK's.
_MOSAIC_PANEL_TYPES = {'ThreeDee': '3D'}


def mosaic_layout(layout: dict) -> dict:
    """The SDK layout dict in the panel-mosaic format (configById + a binary split tree)."""
    config_by_id = {}

    def panel_id(kind: str) -> str:
        return f'{kind}!{len(config_by_id) + 1:x}'

    def convert(content: dict):
        kind = content['type']
        if kind == 'panel':
            name = _MOSAIC_PANEL_TYPES.get(content['panelType'], content['panelType'])
            key = panel_id(name)
            config = dict(content.get('config', {}))
            if 'title' in content:
                config['foxglovePanelTitle'] = content['title']
            config_by_id[key] = config
            return key
        if kind == 'tabs':
            key = panel_id('Tab')
            config_by_id[key] = {}  # reserve the id before the tabs' panels take theirs
            config_by_id[key] = {
                'activeTabIdx': content.get('selectedTabIndex', 0),
                'tabs': [
                    {'title': t['title'], 'layout': convert(t['content'])} for t in content['tabs']
                ],
            }
            return key
        return split(content['direction'], content['items'])

    def split(direction: str, items: list):
        first, rest = items[0], items[1:]
        if not rest:
            return convert(first['content'])
        total = sum(item['proportion'] for item in items)
        return {
            'first': convert(first['content']),
            'second': split(direction, rest),
            'direction': direction,
            'splitPercentage': round(100.0 * first['proportion'] / total, 3),
        }

    root = convert(layout['content'])
    return {
        'configById': config_by_id,
        'globalVariables': {},
        'userNodes': {},
        'playbackConfig': {'speed': 1},
        'layout': root,
    }


def mosaic_layout_json() -> str:
    return _dump(mosaic_layout(json.loads(live_view_layout().to_json())))


def _dump(data: dict) -> str:
    return json.dumps(data, indent=2) + '\n'


FILES = {'layout.json': layout_json, 'layout_lichtblick.json': mosaic_layout_json}


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 1 or not os.path.isdir(argv[0]):
        print('usage: python -m tactile_tools.layout FOLDER (e.g. tactile_ws/foxglove)')
        return 2
    for name, build in FILES.items():
        with open(os.path.join(argv[0], name), 'w') as handle:
            handle.write(build())
    return 0


if __name__ == '__main__':
    sys.exit(main())
