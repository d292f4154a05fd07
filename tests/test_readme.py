"""The README's library example runs as printed, and its two set-up commands are the ones CI
and the docs promise."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()


def test_library_example_runs(monkeypatch, capsys):
    code = re.findall(r"```python\n(.*?)```", README, re.S)[0]
    assert len(code.strip().splitlines()) <= 12
    monkeypatch.chdir(ROOT)
    exec(compile(code, "README.md", "exec"), {})
    out = capsys.readouterr().out
    assert "Pose2D(" in out and ("True" in out or "False" in out)


def test_first_commands_are_main_job_and_tests():
    blocks = re.findall(r"```bash\n(.*?)```", README, re.S)
    assert "mcl localize" in blocks[0] and "pip install -e ." in blocks[0]
    assert blocks[1].strip() == 'pip install -e ".[test]" && python -m pytest -q'
    assert blocks[1].strip() in (ROOT / ".ci" / "run").read_text()


def test_shipped_configs_load():
    from mcl.config import Config, load_config

    assert load_config(ROOT / "configs" / "default.yaml") == Config()
    nav2 = load_config(ROOT / "configs" / "nav2_amcl_params.yaml")
    assert nav2.laser.combination == "nav2" and nav2.motion.kind == "differential"
