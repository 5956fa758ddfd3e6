"""view_probe: a Foxglove protocol client that lists a server's channels with rate and schema."""

import threading
import time

import foxglove
from isolation import free_port
from tactile_tools.foxglove_client import main

from tactile_tools import live_view_core as core


def test_probe_lists_every_channel_with_its_schema_and_rate(capsys):
    context = foxglove.Context()
    channels = core.make_channels(context)
    server = foxglove.start_server(host='127.0.0.1', port=0, context=context)
    url = f'ws://127.0.0.1:{server.port}'  # the port is 0 again once the server stops
    running = True

    def publish():
        while running:
            channels['/view/health'].log({'nodes': []})
            time.sleep(0.05)

    thread = threading.Thread(target=publish, daemon=True)
    thread.start()
    try:
        assert main([url, '--seconds', '1.5']) == 0
    finally:
        running = False
        thread.join()
        server.stop()
    lines = capsys.readouterr().out.splitlines()
    assert f'{url} (foxglove.sdk.v1), {len(core.CHANNELS)} channels:' in lines
    rows = {line.split()[0]: line.split() for line in lines[2:]}
    assert set(rows) == set(core.CHANNELS)
    assert rows['/view/health'][1] == 'tactile_tools.Health' and float(rows['/view/health'][2]) > 5
    assert rows['/view/scene'][1:3] == ['foxglove.SceneUpdate', '0.0']


def test_no_server_is_a_clear_error(capsys):
    url = f'ws://127.0.0.1:{free_port()}'
    assert main([url, '--seconds', '0.1', '--timeout', '0.5']) == 1
    assert f'cannot connect to {url}' in capsys.readouterr().err
