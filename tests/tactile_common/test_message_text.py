"""Messages as the YAML text ros2 topic echo prints: nested types, arrays, bytes, truncation."""

import pytest
import yaml
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from sensor_msgs.msg import Image
from tactile_common.message_text import field_value, message_to_yaml, value_to_yaml

from tactile_msgs.msg import GaussianMixture, QuantityEstimate, TactilePrediction


def test_nested_message_with_sequences_round_trips_through_yaml():
    msg = TactilePrediction(
        tap_id=7,
        model_id='mdn5',
        estimates=[
            QuantityEstimate(
                name='position',
                unit='m',
                mode=0.001,
                mixture=GaussianMixture(
                    weights=[0.25, 0.75], means=[0.0, 0.002], sigmas=[0.001, 0.0005]
                ),
            )
        ],
    )
    text = message_to_yaml(msg)
    data = yaml.safe_load(text)
    assert data['tap_id'] == 7 and data['header']['stamp'] == {'sec': 0, 'nanosec': 0}
    assert data['estimates'][0]['mixture']['means'] == [0.0, 0.002]
    assert (
        text.index('header:') < text.index('tap_id:') < text.index('estimates:')
    )  # field order kept


def test_single_byte_prints_as_a_number_and_byte_arrays_as_lists():
    status = DiagnosticStatus(
        level=DiagnosticStatus.WARN, name='tracker', values=[KeyValue(key='fps', value='30')]
    )
    data = yaml.safe_load(message_to_yaml(status))
    assert data['level'] == 1
    assert data['values'] == [{'key': 'fps', 'value': '30'}]
    image = Image(height=1, width=3, encoding='mono8', step=3, data=[1, 2, 3])
    assert yaml.safe_load(message_to_yaml(image))['data'] == [1, 2, 3]


def test_truncation_and_no_arr():
    image = Image(height=1, width=200, encoding='mono8', step=200, data=list(range(200)))
    data = yaml.safe_load(message_to_yaml(image, truncate_length=5))
    assert data['data'] == [0, 1, 2, 3, 4, '...']
    assert yaml.safe_load(message_to_yaml(image, no_arr=True))['data'] == '<sequence length: 200>'
    assert len(yaml.safe_load(message_to_yaml(image, truncate_length=None))['data']) == 200


def test_field_paths():
    msg = TactilePrediction(model_id='mdn5')
    assert value_to_yaml(field_value(msg, 'model_id')).strip() == 'mdn5'
    assert yaml.safe_load(value_to_yaml(field_value(msg, 'header.stamp'))) == {
        'sec': 0,
        'nanosec': 0,
    }
    with pytest.raises(KeyError, match="'nope' is not a field of Header"):
        field_value(msg, 'header.nope')
