"""Static checks of the RAPID server module against the Python codec (no controller here).

These cannot prove the module runs on an IRC5; they catch drift between the
module and protocol.py (codes, parameter lengths, joint limits) and unbalanced
blocks, the mistakes a reader of the module would not see.
"""

import re
from pathlib import Path

import pytest
from abb_rapid_bridge.protocol import Command
from abb_rapid_bridge.sim_core import IRB120_JOINT_LIMITS_DEG

from abb_rapid_bridge import protocol

RAPID = Path(__file__).resolve().parents[2] / 'src' / 'abb_rapid_bridge' / 'rapid'
SERVER = (RAPID / 'TacTipServer.mod').read_text()
ZONES = (RAPID / 'TacTipWorldZones.mod').read_text()


def code_lines(text):
    return [line.split('!', 1)[0] for line in text.splitlines()]


def body_length_table(text):
    """{code: length} from FUNC BodyLength's TEST/CASE table."""
    func = text[
        text.index('FUNC num BodyLength') : text.index(
            'ENDFUNC', text.index('FUNC num BodyLength')
        )
    ]
    table = {}
    for codes, length in re.findall(r'CASE ([\d, ]+):\s*RETURN (-?\d+);', func):
        for code in codes.split(','):
            table[int(code)] = int(length)
    return table


def test_body_lengths_match_the_codec():
    table = body_length_table(SERVER)
    assert table == {int(c): protocol.request_body_size(c) for c in Command}


def test_every_command_has_a_case_in_execute():
    execute = SERVER[SERVER.index('PROC Execute') :]
    cases = {int(c) for group in re.findall(r'CASE ([\d, ]+):', execute) for c in group.split(',')}
    assert cases == {int(c) for c in Command} - {
        int(Command.CLOSE)
    }  # 99 is handled before Execute
    assert 'IF code = 99 THEN' in SERVER


def test_joint_limits_match_the_irb120_specification():
    low = [
        int(v) for v in re.search(r'JOINT_MIN\{6\} := \[([^\]]+)\]', SERVER).group(1).split(',')
    ]
    high = [
        int(v) for v in re.search(r'JOINT_MAX\{6\} := \[([^\]]+)\]', SERVER).group(1).split(',')
    ]
    assert list(zip(low, high, strict=True)) == [tuple(r) for r in IRB120_JOINT_LIMITS_DEG]


@pytest.mark.parametrize(
    'instruction',
    [
        'SocketCreate',
        'SocketBind',
        'SocketListen',
        'SocketAccept',
        r'SocketReceive clientSocket \RawData',
        r'\ReadNoOfBytes',
        r'UnpackRawBytes request \Network',
        'PackRawBytes',
        'SocketSend',
        'SocketClose',
        'MoveAbsJ',
        'MoveL',
        'MoveC',
        'CJointT()',
        'CRobT(',
        'CalcJointT',
        'currentZone := fine',
    ],
)
def test_uses_the_protocol_instructions(instruction):
    assert instruction in SERVER


def test_replies_are_big_endian():
    for line in code_lines(SERVER):
        if re.search(r'\bPackRawBytes\b|\bUnpackRawBytes\b', line) and (
            '\\Float4' in line or 'UINT' in line
        ):
            assert '\\Network' in line, line


@pytest.mark.parametrize('text', [SERVER, ZONES], ids=['server', 'zones'])
def test_blocks_are_balanced(text):
    words = re.findall(r'\b[A-Z]+\b', '\n'.join(code_lines(text)))
    for opening, closing in [
        ('MODULE', 'ENDMODULE'),
        ('PROC', 'ENDPROC'),
        ('FUNC', 'ENDFUNC'),
        ('WHILE', 'ENDWHILE'),
        ('FOR', 'ENDFOR'),
        ('TEST', 'ENDTEST'),
    ]:
        assert words.count(opening) == words.count(closing), opening
    # IF ... THEN blocks (single-line IF without THEN does not occur in these modules)
    assert words.count('THEN') - words.count('ELSEIF') == words.count('ENDIF')


def test_socket_errors_return_to_listening():
    serve = SERVER[
        SERVER.index('PROC ServeClient') : SERVER.index(
            'ENDPROC', SERVER.index('PROC ServeClient')
        )
    ]
    assert 'ERROR' in serve and 'RETURN;' in serve.split('ERROR', 1)[1]
    main = SERVER[SERVER.index('PROC main') : SERVER.index('ENDPROC', SERVER.index('PROC main'))]
    assert 'WHILE TRUE DO' in main and 'AcceptClient' in main


def test_safe_default_speed_matches_the_sim():
    assert 'currentSpeed := [20, 30, 200, 15]' in SERVER  # v20, 30 deg/s


@pytest.mark.parametrize('text', [SERVER, ZONES], ids=['server', 'zones'])
def test_string_literals_fit_rapid_strings(text):
    """RAPID strings (and TPWrite lines) hold at most 80 characters."""
    for line in code_lines(text):
        for literal in re.findall(r'"([^"]*)"', line):
            assert len(literal) <= 80, literal
        if 'TPWrite' in line:
            assert sum(len(x) for x in re.findall(r'"([^"]*)"', line)) <= 64, (
                line
            )  # leaves room for numbers
