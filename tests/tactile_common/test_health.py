from tactile_common.health import HealthCounters


def test_rejections_are_counted_and_warnings_rate_limited():
    now = [0.0]
    health = HealthCounters(warn_period_s=5.0, clock=lambda: now[0])
    assert health.reject('bad_encoding') is True
    assert health.reject('bad_encoding') is False
    assert health.reject('wrong_size') is True
    now[0] = 5.1
    assert health.reject('bad_encoding') is True
    health.accept('frames')
    snap = health.snapshot()
    assert snap['rejected.bad_encoding'] == '3'
    assert snap['rejected.wrong_size'] == '1'
    assert snap['rejected.total'] == '4'
    assert snap['accepted.frames'] == '1'
