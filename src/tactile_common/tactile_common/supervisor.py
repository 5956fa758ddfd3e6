"""Keep one node of the launch-free graph running, as ``ros2 launch``'s ``respawn`` does.

``tactile_ws/up.sh`` starts each node through ``python -m tactile_common.supervisor run
--name NAME --run-dir RUN -- CMD...``. The supervisor runs CMD (its output appended to
``RUN/NAME.log``, its pid in ``RUN/NAME.pid``) and, when it exits, starts it again after a
backoff (1, 2, 4 ... s, at most 30 s; a run of 30 s or more resets it), until it has
restarted it ``max_restarts`` times within ``window_s`` seconds: then the node is left down
and reported. A node that exits before ``--armed-by FILE`` exists (up.sh creates it once
the graph is up) is not restarted: the bring-up failed, and up.sh reports it. Each exit
and restart goes to ``RUN/restarts.log`` and the node's log; the node's state (pid,
restarts, last exit code and reason) to ``RUN/supervisors/NAME.json``, which
``status.sh`` shows (``show``). SIGTERM or SIGINT stops the supervisor at once, leaving
the node running: ``down.sh`` stops the supervisors first, so nothing restarts, then
every node by its pid.

A node killed by a signal (SIGKILL: a crash, the OOM killer) leaves its Fast DDS shared
memory segments in /dev/shm. The supervisor notes which segments the node has open while
it runs and removes those of them no live process uses once it is dead (a dead node's
segments are its own; another participant's are still open in that participant).
"""

from __future__ import annotations

import argparse
import json
import os
import select
import signal
import subprocess
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

from tactile_common.atomic_file import write_atomically

SHM = Path('/dev/shm')
#: How often the node's open shared-memory segments are noted: often while it starts (its
#: participant creates its own then), rarely after.
SNAPSHOT_S = (2.0, 10.0)
STARTUP_S = 20.0
STATE_DIR = 'supervisors'


@dataclass(frozen=True)
class RestartPolicy:
    """When to restart: exponential backoff, and a limit on restarts within a window."""

    first_delay_s: float = 1.0
    max_delay_s: float = 30.0
    max_restarts: int = 5
    window_s: float = 60.0
    stable_s: float = 30.0  # a run at least this long resets the backoff


@dataclass
class RestartHistory:
    """The restarts so far; ``after_exit`` says how long to wait before the next (or None)."""

    policy: RestartPolicy
    times: list[float] = field(default_factory=list)
    streak: int = 0

    def after_exit(self, now: float, ran_for_s: float) -> float | None:
        """Seconds to wait before restarting a node that exited at ``now`` after running
        ``ran_for_s`` seconds; None once ``max_restarts`` restarts fell within the window."""
        recent = [t for t in self.times if now - t < self.policy.window_s]
        if len(recent) >= self.policy.max_restarts:
            return None
        # exits in a row, each after a short run; a stable run begins a new streak
        self.streak = 1 if ran_for_s >= self.policy.stable_s else self.streak + 1
        self.times = [*recent, now]
        return min(self.policy.first_delay_s * 2.0 ** (self.streak - 1), self.policy.max_delay_s)


def exit_reason(returncode: int) -> str:
    """'exited with code 1', 'killed by SIGKILL' (Popen's negative code for a signal)."""
    if returncode < 0:
        try:
            return f'killed by {signal.Signals(-returncode).name}'
        except ValueError:
            return f'killed by signal {-returncode}'
    return f'exited with code {returncode}'


def shm_in_use(pids) -> set[str]:
    """Names of the /dev/shm files these processes have mapped or open."""
    names = set()
    for pid in pids:
        proc = Path(f'/proc/{pid}')
        try:
            for line in (proc / 'maps').read_text().splitlines():
                if '/dev/shm/' in line:
                    names.add(line.rsplit('/dev/shm/', 1)[1].split(' ')[0])
            for fd in (proc / 'fd').iterdir():
                try:
                    target = os.readlink(fd)
                except OSError:
                    continue
                if target.startswith('/dev/shm/'):
                    names.add(target[len('/dev/shm/') :])
        except OSError:
            continue
    return names


def live_pids() -> list[int]:
    return [int(p.name) for p in Path('/proc').iterdir() if p.name.isdigit()]


def remove_dead_segments(candidates: set[str], shm: Path = SHM) -> list[str]:
    """Remove the Fast DDS segments among ``candidates`` (a dead node's) that no live process
    has mapped or open; a port's mutex goes only with its port. Returns the removed names."""
    fastdds = {n for n in candidates if n.startswith(('fastrtps_', 'fastdds_', 'sem.fast'))}
    if not fastdds:
        return []
    in_use = shm_in_use(live_pids())
    removed = []
    for name in sorted(fastdds - in_use):
        if name.startswith('sem.'):
            continue
        try:
            (shm / name).unlink()
            removed.append(name)
        except OSError:
            continue
    existing = {p.name for p in shm.iterdir()} if shm.is_dir() else set()
    for name in sorted(fastdds - in_use):
        port = name[len('sem.') : -len('_mutex')] if name.endswith('_mutex') else None
        if name.startswith('sem.') and port and port not in existing:
            try:
                (shm / name).unlink()
                removed.append(name)
            except OSError:
                continue
    return removed


@dataclass
class NodeState:
    """What ``RUN/supervisors/NAME.json`` holds (and ``status.sh`` shows)."""

    name: str
    supervisor_pid: int
    state: str = 'starting'  # running | restarting | down | stopped
    pid: int | None = None
    started_at: float | None = None
    restarts: int = 0
    last_exit_code: int | None = None
    last_reason: str = ''
    last_exit_at: float | None = None
    last_log_line: str = ''
    next_start_at: float | None = None
    respawn: bool = True
    why_down: str = ''
    removed_segments: int = 0


class Stopped(Exception):
    """SIGTERM or SIGINT reached the supervisor (down.sh, or up.sh giving up)."""


def _timestamp(when: float) -> str:
    return time.strftime('%H:%M:%S', time.localtime(when))


def last_line(path: Path, tail_bytes: int = 4096) -> str:
    try:
        with open(path, 'rb') as log:
            log.seek(max(log.seek(0, os.SEEK_END) - tail_bytes, 0))
            lines = [ln for ln in log.read().decode(errors='replace').splitlines() if ln.strip()]
    except OSError:
        return ''
    lines = [ln for ln in lines if not ln.startswith('[supervisor]')]
    return lines[-1].strip()[:300] if lines else ''


class Supervisor:
    """Runs one node's command, restarting it under ``policy`` (or not, ``respawn=False``)."""

    def __init__(
        self, name, run_dir, command, policy=RestartPolicy(), respawn=True, armed_by=None, shm=SHM
    ):
        self.name = name
        self.armed_by = Path(armed_by) if armed_by else None
        self.run_dir = Path(run_dir)
        self.command = list(command)
        self.history = RestartHistory(policy)
        self.shm = shm
        self.log_path = self.run_dir / f'{name}.log'
        self.state_path = self.run_dir / STATE_DIR / f'{name}.json'
        self.state = NodeState(name=name, supervisor_pid=os.getpid(), respawn=respawn)
        self.spawning = False  # a stop waits until the node's pid is on disk (no orphan)
        self.stop_pending = False

    def on_signal(self, _signum, _frame):
        if self.spawning:
            self.stop_pending = True
        else:
            raise Stopped

    def save(self) -> None:
        write_atomically(self.state_path, json.dumps(asdict(self.state), indent=1) + '\n')

    def note(self, text: str) -> None:
        """One line to RUN/restarts.log and to the node's own log."""
        stamp = time.strftime('%Y-%m-%dT%H:%M:%S')
        with open(self.run_dir / 'restarts.log', 'a') as out:
            out.write(f'{stamp} {self.name}: {text}\n')
        with open(self.log_path, 'a') as out:
            out.write(f'[supervisor] {stamp} {text}\n')

    def spawn(self) -> subprocess.Popen:
        """Start the node; SIGTERM/SIGINT wait until its pid is on disk (no orphan). Not by
        blocking them: the node would inherit the blocked mask and ignore down.sh."""
        self.spawning = True
        try:
            with open(self.log_path, 'ab') as log:
                child = subprocess.Popen(
                    self.command,
                    stdin=subprocess.DEVNULL,
                    stdout=log,
                    stderr=subprocess.STDOUT,
                    process_group=0,  # down.sh's SIGINT reaches it alone
                    env={**os.environ, 'TACTILE_RESTARTS': str(self.state.restarts)},
                )
            write_atomically(self.run_dir / f'{self.name}.pid', f'{child.pid}\n')
            self.state.pid = child.pid
            self.state.state = 'running'
            self.state.started_at = time.time()
            self.state.next_start_at = None
            self.save()
        finally:
            self.spawning = False
        if self.stop_pending:
            raise Stopped
        return child

    def wait(self, child: subprocess.Popen) -> tuple[int, set[str]]:
        """Wait for the node to exit, noting its open shared-memory segments meanwhile."""
        segments: set[str] = set()
        pidfd = os.pidfd_open(child.pid)
        started = time.monotonic()
        try:
            while True:
                segments |= shm_in_use([child.pid])
                starting = time.monotonic() - started < STARTUP_S
                ready, _, _ = select.select([pidfd], [], [], SNAPSHOT_S[0 if starting else 1])
                if ready:
                    return child.wait(), segments
        finally:
            os.close(pidfd)

    def next_delay(self, now: float, ran_for: float) -> float | None:
        """Seconds until the restart, or None (and why_down set) to leave the node down."""
        if not self.state.respawn:
            self.state.why_down = 'respawn off (--no-respawn)'
            return None
        if self.armed_by and not self.armed_by.exists():
            self.state.why_down = 'exited during the bring-up (not restarted)'
            return None
        delay = self.history.after_exit(now, ran_for)
        if delay is None:
            policy = self.history.policy
            self.state.why_down = (
                f'gave up after {policy.max_restarts} restarts in {policy.window_s:g} s'
            )
        return delay

    def run(self) -> int:
        """Supervise until stopped (0) or the node is left down (1)."""
        signal.signal(signal.SIGTERM, self.on_signal)
        signal.signal(signal.SIGINT, self.on_signal)
        self.save()
        try:
            while True:
                child = self.spawn()
                code, segments = self.wait(child)
                now = time.time()
                ran_for = now - self.state.started_at
                self.state.last_exit_code = code
                self.state.last_reason = exit_reason(code)
                self.state.last_exit_at = now
                self.state.last_log_line = last_line(self.log_path)
                text = f'pid {child.pid} {self.state.last_reason} after {ran_for:.1f} s'
                delay = self.next_delay(now, ran_for)
                if delay is None:
                    self.state.state = 'down'
                    self.note(f'{text}; left down: {self.state.why_down}')
                else:
                    self.state.state = 'restarting'
                    self.state.next_start_at = now + delay
                    self.state.restarts += 1
                    self.note(f'{text}; restart {self.state.restarts} in {delay:g} s')
                self.save()
                if code < 0:  # killed: its segments were never released (in the backoff)
                    self.clean_up(child.pid, segments)
                if delay is None:
                    return 1
                time.sleep(max(self.state.next_start_at - time.time(), 0.0))
        except Stopped:
            self.state.state = 'stopped'
            self.state.next_start_at = None
            self.save()
            return 0

    def clean_up(self, pid: int, segments: set[str]) -> None:
        removed = remove_dead_segments(segments, self.shm)
        if removed:
            self.state.removed_segments += len(removed)
            self.note(f'removed the {len(removed)} Fast DDS shm segments pid {pid} left')
            self.save()


def load_states(run_dir: Path) -> dict[str, dict]:
    states = {}
    for path in sorted((Path(run_dir) / STATE_DIR).glob('*.json')):
        try:
            states[path.stem] = json.loads(path.read_text())
        except (OSError, ValueError):
            continue
    return states


def _pid_running(pid) -> bool:
    try:
        stat = Path(f'/proc/{int(pid)}/stat').read_text()
    except (OSError, TypeError, ValueError):
        return False
    return stat.rsplit(')', 1)[1].split()[0] not in ('Z', 'X')


def describe(state: dict, now: float) -> tuple[bool, str]:
    """(alive, the status line after the name) for one node's state."""
    alive = _pid_running(state.get('pid'))
    history = ''
    if state.get('restarts'):
        history = f'; restarts {state["restarts"]}'
    if state.get('last_reason'):
        history += f'; last exit: {state["last_reason"]} at {_timestamp(state["last_exit_at"])}'
        if state.get('last_log_line'):
            history += f', its log ended: {state["last_log_line"]}'
    if alive:
        unsupervised = ', not supervised' if state.get('state') in ('stopped', 'down') else ''
        return True, f'alive (pid {state["pid"]}{unsupervised}){history}'
    if state.get('state') == 'restarting':
        wait = max((state.get('next_start_at') or now) - now, 0.0)
        return False, f'DEAD, restarting in {wait:.0f} s{history}'
    if state.get('state') == 'down':
        return False, f'DEAD, left down: {state.get("why_down", "")}{history}'
    if state.get('state') == 'stopped':
        return False, f'stopped{history}'
    return False, f'DEAD ({state.get("state")}{history})'


def show(run_dir: Path, out=sys.stdout) -> int:
    """Print one line per supervised node; 1 when any is not running."""
    states = load_states(run_dir)
    now = time.time()
    all_alive = True
    for name, state in states.items():
        alive, text = describe(state, now)
        all_alive &= alive
        log = '' if alive else f' (see {Path(run_dir).resolve() / (name + ".log")})'
        print(f'  {name}: {text}{log}', file=out)
    return 0 if states and all_alive else 1


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog='supervisor', description=__doc__.split('\n\n')[0])
    sub = parser.add_subparsers(dest='command', required=True)
    run = sub.add_parser('run', help='run a node, restarting it when it exits')
    run.add_argument('--name', required=True)
    run.add_argument('--run-dir', required=True, type=Path)
    run.add_argument('--no-respawn', action='store_true', help='record the exit, do not restart')
    defaults = RestartPolicy()
    run.add_argument('--first-delay', type=float, default=defaults.first_delay_s)
    run.add_argument('--max-delay', type=float, default=defaults.max_delay_s)
    run.add_argument('--max-restarts', type=int, default=defaults.max_restarts)
    run.add_argument('--window', type=float, default=defaults.window_s)
    run.add_argument('--armed-by', type=Path, help='restart only once this file exists')
    run.add_argument('cmd', nargs=argparse.REMAINDER, help='-- the command')
    show_parser = sub.add_parser('show', help="print each node's state; 1 if any is down")
    show_parser.add_argument('--run-dir', required=True, type=Path)
    reason = sub.add_parser('exit-reason', help="print a node's last exit ('exited with code 1')")
    reason.add_argument('--run-dir', required=True, type=Path)
    reason.add_argument('--name', required=True)
    reason.add_argument('--wait', type=float, default=3.0, help='for the supervisor to note it')
    args = parser.parse_args(argv)

    if args.command == 'run':
        command = args.cmd[1:] if args.cmd[:1] == ['--'] else args.cmd
        if not command:
            parser.error('run: no command after --')
        (args.run_dir / STATE_DIR).mkdir(parents=True, exist_ok=True)
        policy = RestartPolicy(args.first_delay, args.max_delay, args.max_restarts, args.window)
        supervisor = Supervisor(
            args.name, args.run_dir, command, policy, not args.no_respawn, args.armed_by
        )
        return supervisor.run()
    if args.command == 'show':
        return show(args.run_dir)
    deadline = time.monotonic() + args.wait
    while True:
        state = load_states(args.run_dir).get(args.name, {})
        if state.get('last_reason') or time.monotonic() >= deadline:
            break
        time.sleep(0.1)
    print(state.get('last_reason') or 'exit not recorded')
    return 0


if __name__ == '__main__':
    sys.exit(main())
