"""The README's Python examples run as written."""

import pathlib
import re


def test_readme_examples_run():
    text = (pathlib.Path(__file__).resolve().parents[1] / "README.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    assert len(blocks) >= 2
    namespace: dict = {}
    for code in blocks:  # later blocks use names from earlier ones
        exec(compile(code, "README.md", "exec"), namespace)
    assert namespace["plan"].found
