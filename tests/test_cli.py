import subprocess
import sys


def run(*args):
    return subprocess.run([sys.executable, "-m", "ompl_handnet.cli", *args], capture_output=True, text=True)


def test_info_lists_the_hand():
    r = run("info")
    assert r.returncode == 0, r.stderr
    out = r.stdout
    for s in ("allegro_left", "joint_15.0", "palm_link#2", "link_15.0_tip", "excluded", "186", "example-robot-data"):
        assert s in out


def test_info_unknown_hand_is_a_clear_error():
    r = run("info", "nope")
    assert r.returncode == 2
    assert "unknown hand 'nope'" in r.stderr and "Traceback" not in r.stderr
