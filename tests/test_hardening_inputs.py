"""Hardening of the inputs a user names (issue 20): devices, FIFOs and links to them, paths
too long, scenario files too large, too deep, too many followers, control characters.

Every case is one line on stderr naming the file (and the key and value) with exit code 2,
in bounded time and memory: each command runs in a child process with a timeout and an
address-space limit, so a hang or a runaway read fails the test instead of hanging it.
"""
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

import pytest

from formation_fmu.scenarios.generate import chain_toml
from formation_fmu.scenarios.reader import (MAX_DEPTH, MAX_DESCRIPTION, MAX_FILE_BYTES,
                                            MAX_FOLLOWERS, ScenarioFileError, loads)

FORMATION = Path(sys.executable).with_name("formation")
#: Seconds a refused input may take, the child's start (imports) included.
BOUND = 60
#: Address space of the child [bytes]: enough for the command, not for a runaway read.
MEMORY = 2 * 2**30


def _limit_memory():
    resource.setrlimit(resource.RLIMIT_AS, (MEMORY, MEMORY))


def formation(*args, cwd=None, stdout=False):
    """``formation ARGS`` in a child: (exit code, stderr; stdout too with *stdout*); a hang
    fails the test."""
    try:
        p = subprocess.run([str(FORMATION), *map(str, args)], capture_output=True, text=True,
                           timeout=BOUND, cwd=cwd, preexec_fn=_limit_memory)
    except subprocess.TimeoutExpired:
        pytest.fail(f"formation {' '.join(map(str, args))[:200]} did not end within {BOUND} s")
    return p.returncode, (p.stdout + p.stderr if stdout else p.stderr)


def _one_line(err):
    assert "Traceback" not in err, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    return lines[0]


# -- R8: devices, FIFOs, links to them ---------------------------------------------------


def _fifo(d, name):
    p = d / name
    os.mkfifo(p)
    return p


def _link_to_zero(d, name):
    p = d / name
    p.symlink_to("/dev/zero")
    return p


_SPECIAL = [("dev-zero", lambda d: Path("/dev/zero"), "a character device"),
            ("fifo-ssp", lambda d: _fifo(d, "x.ssp"), "a FIFO"),
            ("fifo-toml", lambda d: _fifo(d, "f.toml"), "a FIFO"),
            ("fifo-ssd", lambda d: _fifo(d, "s.ssd"), "a FIFO"),
            ("link-ssd", lambda d: _link_to_zero(d, "s.ssd"), "a character device"),
            ("link-toml", lambda d: _link_to_zero(d, "f.toml"), "a character device"),
            ("link-ssp", lambda d: _link_to_zero(d, "x.ssp"), "a character device")]


@pytest.mark.parametrize("command, make, kind", [
    pytest.param(command, make, kind, id=f"{name}-{command}")
    for command in ("run", "validate") for name, make, kind in _SPECIAL
    if not (command == "validate" and name.endswith("toml"))])   # validate: FMUs and systems
def test_a_device_or_fifo_is_refused_at_once(tmp_path, make, kind, command):
    path = make(tmp_path)
    if command == "run":
        code, err = formation("run", path, "--no-progress", cwd=tmp_path)
        line = _one_line(err)
    else:
        code, err = formation("validate", path, cwd=tmp_path, stdout=True)
        line = err.strip().splitlines()[-1]
    assert "Traceback" not in err, err
    assert code == 2 if command == "run" else code in (1, 2), err
    assert str(path) in line and kind in line and "not a regular file" in line, err


def test_a_folder_whose_ssd_is_a_link_to_dev_zero(tmp_path):
    d = tmp_path / "sys"
    d.mkdir()
    _link_to_zero(d, "SystemStructure.ssd")
    code, err = formation("run", d, "--no-progress", cwd=tmp_path)
    line = _one_line(err)
    assert code == 2 and "SystemStructure.ssd" in line and "character device" in line, err


# -- R18: a path too long for the system ------------------------------------------------------


@pytest.mark.parametrize("suffix", [".ssp", ".toml", ".ssd", ""])
def test_a_path_too_long_is_one_line(tmp_path, suffix):
    path = "x" * 4100 + suffix
    code, err = formation("run", path, "--no-progress", cwd=tmp_path)
    line = _one_line(err)
    assert code == 2 and "too long" in line, err
    assert len(line) < 600, "the message shortens the path"


# -- R20: a scenario file too large, a description too long -----------------------------------


def test_a_scenario_file_over_the_size_limit_is_refused_before_parsing(tmp_path):
    p = tmp_path / "big.toml"
    text = chain_toml(2).replace('name = "chain2"',
                                 'name = "big"\ndescription = "' + "a" * (50 * 2**20) + '"')
    p.write_text(text)
    code, err = formation("run", p, "--no-progress", cwd=tmp_path)
    line = _one_line(err)
    assert code == 2 and str(p) in line and f"larger than {MAX_FILE_BYTES} bytes" in line, err


def test_a_description_over_its_limit_is_refused_with_its_own_message():
    text = chain_toml(1).replace('name = "chain1"',
                                 f'name = "d"\ndescription = "{"a" * (MAX_DESCRIPTION + 1)}"')
    with pytest.raises(ScenarioFileError, match=rf"f.toml: description = 'aaaa.*: "
                       rf"{MAX_DESCRIPTION + 1} characters, more than {MAX_DESCRIPTION}"):
        loads(text, "f.toml")
    ok = chain_toml(1).replace('name = "chain1"',
                               f'name = "d"\ndescription = "{"a" * MAX_DESCRIPTION}"')
    assert loads(ok).scenario.description == "a" * MAX_DESCRIPTION


def test_the_longest_description_makes_an_ssp_the_tool_reads_back(build_dir, tmp_path):
    """The limit at the input holds what the archive checks downstream accept (a 50 MB
    description used to pass the file's checks and make an .ssp refused as a zip bomb)."""
    p = tmp_path / "d.toml"
    p.write_text(chain_toml(1).replace('name = "chain1"',
                                       f'name = "d"\ndescription = "{"a" * MAX_DESCRIPTION}"'))
    code, err = formation("run", p, "--no-progress", "--stop-time", "0.01", "--build-dir",
                          build_dir, "--out", tmp_path / "out", cwd=tmp_path)
    assert code == 0, err


# -- R10: linear checks, a stated size limit ----------------------------------------------------


def _load_in_child(code):
    """Run *code* (which loads a scenario) in a child with the time bound; its stdout."""
    try:
        p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                           timeout=BOUND, preexec_fn=_limit_memory)
    except subprocess.TimeoutExpired:
        pytest.fail(f"loading did not end within {BOUND} s")
    assert p.returncode == 0, p.stderr
    return p.stdout


def test_a_chain_at_the_size_limit_loads_in_linear_time():
    """A chain of MAX_FOLLOWERS (a 1,000-chain took 28 s, 3,000 never finished): loads well
    within the bound, and the time per follower does not grow with the chain."""
    out = _load_in_child(
        "import time\n"
        "from formation_fmu.scenarios.generate import chain_toml\n"
        "from formation_fmu.scenarios.reader import MAX_FOLLOWERS, loads\n"
        "def t(n):\n"
        "    text = chain_toml(n)\n"
        "    best = 1e9\n"
        "    for _ in range(3):\n"
        "        t0 = time.perf_counter(); sf = loads(text); best = min(best, time.perf_counter() - t0)\n"
        "    assert len(sf.followers) == n\n"
        "    return best\n"
        "small, big = t(MAX_FOLLOWERS // 8), t(MAX_FOLLOWERS)\n"
        "print(small, big)\n")
    small, big = map(float, out.split())
    assert big < 10.0, f"{MAX_FOLLOWERS} followers loaded in {big:.2f} s"
    # 8x the followers: linear is 8x; quadratic would be 64x. Allow noise up to 20x.
    assert big / small < 20.0, f"{small:.3f} s -> {big:.3f} s for 8x the followers"


def test_more_followers_than_the_limit_is_one_line():
    with pytest.raises(ScenarioFileError, match=rf"f.toml: followers = \[...\]: "
                       rf"{MAX_FOLLOWERS + 1} followers, more than the {MAX_FOLLOWERS}"):
        loads(chain_toml(MAX_FOLLOWERS + 1), "f.toml")


def test_a_cycle_at_the_end_of_a_long_chain_is_found_in_linear_time():
    """The cycle walk is linear too: a chain of MAX_FOLLOWERS whose last two follow each
    other (every walk before them went the whole way to the leader: cubic before)."""
    n = MAX_FOLLOWERS
    text = chain_toml(n).replace(f'follows = "follower{n - 2}"', f'follows = "follower{n}"')
    t0 = time.perf_counter()
    with pytest.raises(ScenarioFileError, match=rf"f.toml: followers\[{n - 2}\].follows = "
                       rf"'follower{n}': a cycle of followers that never reaches the leader: "
                       rf"follower{n - 1} -> follower{n} -> follower{n - 1}$"):
        loads(text, "f.toml")
    assert time.perf_counter() - t0 < 5.0


def test_a_long_cycle_is_named_in_a_short_line():
    n = MAX_FOLLOWERS
    text = chain_toml(n).replace('follows = "leader"', f'follows = "follower{n}"', 1)
    with pytest.raises(ScenarioFileError, match=rf"followers\[0\].follows = 'follower{n}': a "
                       rf"cycle of followers that never reaches the leader: follower1 -> "
                       rf"follower{n} -> follower{n - 1} -> .* -> follower2 -> follower1$") as e:
        loads(text, "f.toml")
    assert len(str(e.value)) < 400 and f"({n - 5} more)" in str(e.value)


# -- R9: values nested too deep ----------------------------------------------------------------


@pytest.mark.parametrize("open_, close", [("[", "]"), ("{a = ", "}")], ids=["arrays", "tables"])
@pytest.mark.parametrize("depth", [10**5, 200])
def test_values_nested_deep_are_one_line(open_, close, depth):
    text = chain_toml(1) + "deep = " + open_ * depth + "1" + close * depth + "\n"
    with pytest.raises(ScenarioFileError) as e:
        loads(text, "f.toml")
    message = str(e.value)
    assert message.startswith("f.toml: ") and "\n" not in message and len(message) < 400
    assert "nested" in message and str(MAX_DEPTH) in message


def test_the_cli_refuses_a_value_nested_deep(tmp_path):
    p = tmp_path / "deep.toml"
    p.write_text(chain_toml(1) + "deep = " + "[" * 10**5 + "]" * 10**5 + "\n")
    code, err = formation("run", p, "--no-progress", cwd=tmp_path)
    line = _one_line(err)
    assert code == 2 and str(p) in line and "nested" in line, err


# -- R11: control characters XML cannot hold ----------------------------------------------------


@pytest.mark.parametrize("char", ["\\u0001", "\\u001f", "\\u0000", "\\ufffe", "\\uffff"])
def test_a_description_with_a_character_xml_cannot_hold_is_refused(char):
    text = chain_toml(1).replace('name = "chain1"', f'name = "c"\ndescription = "a{char}b"')
    code = int(char[2:], 16)
    with pytest.raises(ScenarioFileError, match=rf"f.toml: description = 'a.*b': holds the "
                       rf"character U\+{code:04X}, which an SSP file \(XML 1.0\) cannot hold"):
        loads(text, "f.toml")


def test_a_description_keeps_tabs_and_line_breaks(build_dir, tmp_path):
    text = chain_toml(1).replace('name = "chain1"', 'name = "c"\ndescription = "a\\tb\\nc"')
    assert loads(text).scenario.description == "a\tb\nc"


@pytest.mark.parametrize("command", ["run", "write-ssp"])
def test_the_cli_refuses_a_control_character_in_one_line(build_dir, tmp_path, command):
    p = tmp_path / "c.toml"
    p.write_text(chain_toml(1).replace('name = "chain1"', 'name = "c"\ndescription = "a\\u0001b"'))
    extra = ["--no-progress"] if command == "run" else [tmp_path / "ssp"]
    code, err = formation(command, p, *extra, "--build-dir", build_dir, cwd=tmp_path)
    line = _one_line(err)
    assert code == 2 and str(p) in line and "U+0001" in line, err


# -- issue 19: schedule entries that cannot act ----------------------------------------------


@pytest.mark.parametrize("profile", ["line", "circle", "sinusoid", "eight"])
@pytest.mark.parametrize("var", ["v_in", "omega_in"])
def test_a_leader_input_scheduled_on_a_closed_form_leader_is_refused(profile, var):
    text = chain_toml(1).replace('profile = "line"', f'profile = "{profile}"') + (
        f'\n[[schedule]]\ntime = 0.5\nset = {{ "leader.{var}" = 0.0 }}\n')
    with pytest.raises(ScenarioFileError, match=rf'f.toml: schedule\[0\].set."leader.{var}" = '
                       rf"0.0: leader.{var} acts only with leader.profile = 'input' \(this "
                       rf"leader's profile is '{profile}'\)"):
        loads(text, "f.toml")


def test_a_leader_input_is_scheduled_on_an_input_leader():
    text = chain_toml(1).replace('profile = "line"', 'profile = "input"') + (
        '\n[[schedule]]\ntime = 0.5\nset = { "leader.v_in" = 0.0 }\n')
    assert loads(text).schedule[0].values == (("leader.v_in", "input", 0.0),)


def test_the_cli_refuses_a_leader_input_on_a_line_leader(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text(chain_toml(1) + '\n[[schedule]]\ntime = 0.5\nset = { "leader.v_in" = 0.0 }\n')
    code, err = formation("run", p, "--no-progress", cwd=tmp_path)
    line = _one_line(err)
    assert code == 2 and str(p) in line and "leader.v_in" in line, err


def test_entries_past_the_stop_time_are_noted_in_one_line(build_dir, tmp_path):
    p = tmp_path / "s.toml"
    p.write_text(chain_toml(1) + '\n[[schedule]]\ntime = 0.05\nset = { "follower1.rho_d" = 2.0 }'
                 '\n\n[[schedule]]\ntime = 0.5\nset = { "follower1.rho_d" = 1.0 }'
                 '\n\n[[schedule]]\ntime = 0.8\nset = { "follower1.phi_d" = 0.1 }\n')
    r = subprocess.run([str(FORMATION), "run", str(p), "--no-progress", "--stop-time", "0.1",
                        "--build-dir", str(build_dir), "--out", str(tmp_path / "out")],
                       capture_output=True, text=True, timeout=BOUND, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    notes = [line for line in r.stdout.splitlines() if line.startswith("note:")]
    assert notes == [f"note: {p}: schedule[1], schedule[2] (t = 0.5, 0.8 s) are after the stop "
                     "time 0.1 s: not applied"], r.stdout
