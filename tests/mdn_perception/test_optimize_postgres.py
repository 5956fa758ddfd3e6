"""Two optimize workers share one study in a real PostgreSQL server (a private cluster).

Integration: Debian's PostgreSQL 15 server programs (initdb, pg_ctl) start a throw-away
cluster on 127.0.0.1 with password (scram-sha-256) authentication, as a lab's server would
have; two ``optimize`` processes get the one ``postgresql://`` URL docs/mdn_perception.md
documents (psycopg 3, the driver SQLAlchemy 2 maps it to). They must split the study's
trials between them with no number repeated, and both must write the same best.
"""

import json
import os
import pwd
import shutil
import subprocess
import tempfile
from pathlib import Path

import optuna
import psycopg
import pytest
import test_optimize
from isolation import free_port
from optuna.trial import TrialState

PG_BIN = Path('/usr/lib/postgresql/15/bin')
PASSWORD = 'tactip-test'
tiny_h5 = test_optimize.tiny_h5  # the same tiny data set as the SQLite study tests


def _as_server_user():
    """The command prefix that runs the server programs: PostgreSQL refuses to run as root."""
    if os.geteuid() != 0:
        return [], None
    try:
        account = pwd.getpwnam('postgres')
    except KeyError:
        pytest.skip('running as root and there is no postgres user to run the server as')
    return ['runuser', '-u', 'postgres', '--'], account


@pytest.fixture
def postgres_url():
    """URL of a fresh database in a private cluster on 127.0.0.1; the cluster stops after."""
    missing = [name for name in ('initdb', 'pg_ctl') if not (PG_BIN / name).is_file()]
    if missing:
        pytest.skip(f'no PostgreSQL 15 server programs ({", ".join(missing)} not in {PG_BIN})')
    prefix, account = _as_server_user()
    # Not pytest's tmp_path: its parents are private to root, the server user must get in.
    folder = Path(tempfile.mkdtemp(prefix='tactile-pg-'))
    password_file = folder / 'password'
    password_file.write_text(PASSWORD + '\n')
    if account:
        for path in (folder, password_file):
            os.chown(path, account.pw_uid, account.pw_gid)
    data, log, port = folder / 'data', folder / 'server.log', free_port()

    def server(*args, timeout=60):
        result = subprocess.run(
            [*prefix, *map(str, args)], capture_output=True, text=True, timeout=timeout
        )
        assert result.returncode == 0, f'{args[0]} failed:\n{result.stdout}{result.stderr}'

    server(
        PG_BIN / 'initdb',
        '-D',
        data,
        '-U',
        'optuna',
        f'--pwfile={password_file}',
        '--auth-local=trust',
        '--auth-host=scram-sha-256',
        '--no-sync',
        '--encoding=UTF8',
        '--locale=C',
    )
    options = f'-c listen_addresses=127.0.0.1 -p {port} -k {folder} -c fsync=off'
    try:
        server(PG_BIN / 'pg_ctl', '-D', data, '-l', log, '-o', options, '-w', 'start')
        base = f'postgresql://optuna:{PASSWORD}@127.0.0.1:{port}'
        with psycopg.connect(f'{base}/postgres', autocommit=True) as connection:
            connection.execute('CREATE DATABASE studies')
        yield f'{base}/studies'
    finally:
        if (data / 'postmaster.pid').exists():
            server(PG_BIN / 'pg_ctl', '-D', data, '-m', 'fast', '-w', 'stop')
        shutil.rmtree(folder, ignore_errors=True)


def test_two_workers_share_one_study_on_postgresql(postgres_url, tiny_h5, tmp_path):
    total = 12  # enough that neither worker, started a few seconds apart, does it all
    results = [tmp_path / f'worker{seed}.json' for seed in (1, 2)]
    workers = [
        test_optimize._worker(
            tiny_h5, postgres_url, total, '--sampler-seed', str(seed), '--params-out', str(out)
        )
        for seed, out in zip((1, 2), results, strict=True)
    ]
    outputs = [w.communicate(timeout=240)[0].decode() for w in workers]
    for worker, output in zip(workers, outputs, strict=True):
        assert worker.returncode == 0, output
        assert PASSWORD not in output  # the URL is printed with its password masked

    study = optuna.load_study(study_name='shared', storage=postgres_url)
    trials = study.get_trials()
    numbers = [t.number for t in trials]
    assert len(numbers) == len(set(numbers)), f'a trial number repeated: {numbers}'
    real = [t for t in trials if not t.user_attrs.get('surplus')]
    assert sorted(t.number for t in real) == list(range(total))
    assert all(t.state == TrialState.COMPLETE for t in real)
    ran_by = [t.user_attrs['worker'] for t in real]
    assert len(set(ran_by)) == 2, f'trial workers in order: {ran_by}'
    # each worker waited for the other's last trial, so both wrote the whole study's best
    written = [json.loads(path.read_text()) for path in results]
    for result in written:
        assert result['best_trial'] == study.best_trial.number
        assert result['params'] == study.best_trial.params
        assert result['trials']['complete'] == total
        assert result['storage'].startswith('postgresql://optuna:***@127.0.0.1:')
