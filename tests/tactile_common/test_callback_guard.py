"""CallbackGuard: an exception is counted, logged once per kind, and never escapes."""

from tactile_common.callback_guard import CallbackGuard
from tactile_common.health import HealthCounters


def test_exceptions_are_counted_logged_once_per_kind_and_answered_with_the_fallback():
    health, lines, errors = HealthCounters(), [], []
    guard = CallbackGuard(health, lines.append, on_error=lambda name, e: errors.append(name))

    def handler(value):
        if value < 0:
            raise ValueError(f'negative {value}')
        if value == 0:
            raise ZeroDivisionError('zero')
        return value * 2

    wrapped = guard.wrap('tap', handler, fallback=lambda value: 'refused')
    assert wrapped(3) == 6
    assert [wrapped(v) for v in (-1, -2, 0, 0)] == ['refused'] * 4
    assert health.rejected['internal_error'] == 4
    assert len(lines) == 2  # one ValueError and one ZeroDivisionError traceback
    assert 'internal error in tap' in lines[0] and 'ValueError: negative -1' in lines[0]
    assert errors == ['tap'] * 4
    assert guard.wrap('other', handler)(-1) is None  # another callback: logged again
    assert len(lines) == 3


def test_a_failing_recovery_is_counted_too():
    health, lines = HealthCounters(), []

    def recover(name, error):
        raise RuntimeError('recovery failed')

    guard = CallbackGuard(health, lines.append, on_error=recover)
    guard.wrap('tick', lambda: 1 / 0)()
    assert health.rejected['internal_error'] == 2
    assert 'internal error in tick (recovery)' in lines[1]
