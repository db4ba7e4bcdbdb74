"""The README's Python example runs as written."""

import re
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"


def test_readme_python_example_runs(capsys):
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)
    assert blocks, "README has no python example"
    namespace: dict = {}
    exec(compile(blocks[0], str(README), "exec"), namespace)
    res, few = namespace["res"], namespace["few"]
    assert res.times.shape == (8, 6) and res.error_curve.shape == (8, 7)
    assert few.n_used.shape == (8,)
    assert "[" in capsys.readouterr().out
