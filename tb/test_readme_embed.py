"""The README's example of embedding ``OrbTop`` in an Amaranth design runs as printed."""

import re
from pathlib import Path

README = Path(__file__).resolve().parent.parent / "README.md"


def readme_block(heading):
    """The first ```python block after the Markdown heading ``heading``."""
    text = README.read_text()
    section = text.split(f"\n{heading}\n", 1)[1]
    return section.split("```python\n", 1)[1].split("\n```", 1)[0]


def test_embedding_example_elaborates_to_verilog():
    code = readme_block("### Embedding the core in an Amaranth design")
    namespace = {"__name__": "readme_example"}
    exec(compile(code, "README.md (embedding example)", "exec"), namespace)
    text = namespace["text"]
    top = text[text.index("module vision("):]
    top = top[:top.index("endmodule")]
    ports = dict((name, int(msb) + 1 if msb else 1) for msb, name in re.findall(
        r"^\s*(?:input|output)\s+(?:wire\s+|reg\s+)?(?:\[(\d+):0\]\s*)?(\S+?)\s*;", top,
        re.MULTILINE))
    assert ports["video__tdata"] == 8 and ports["video__tuser"] == 1
    assert ports["records__tdata"] == 328 and ports["records__tready"] == 1
    assert ports["keypoints"] == 32 and {"clk", "rst"} <= set(ports)
    # The core is inside, as its own module.
    assert "\\vision.orb  orb (" in top
