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


def test_demo_command(tmp_path):
    """The main job: plan, verify on the exact geometry, execute in MuJoCo, write the pictures."""
    import json
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-m", "ompl_handnet.cli", "demo", "--out", str(tmp_path)],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr
    s = json.loads((tmp_path / "demo.json").read_text())
    assert s["exact_valid"] and s["simulation"]["steps_with_object_contact"] == 0
    assert s["simulation"]["steps_with_self_contact"] == 0 and s["simulation"]["min_distance_mm"] > 0
    assert (tmp_path / "demo.png").stat().st_size > 10_000 and (tmp_path / "demo.gif").stat().st_size > 10_000
