"""Replace one section of bench/REPORT.md (or append it): the bench files that are not parts
of bench/run.py (truth.py: section h, wave.py: section i) write their own section this way."""

import os

HERE = os.path.dirname(os.path.abspath(__file__))


def write_section(heading: str, lines: list[str]) -> None:
    """``lines`` (starting with ``heading``) in place of the section under ``heading``: up to
    the next "## " heading, or at the end when the report has no such section yet."""
    write_section_in(os.path.join(HERE, "REPORT.md"), heading, lines)


def write_section_in(path: str, heading: str, lines: list[str]) -> None:
    """`write_section` in another bench file (bench/PARALLEL.md's section q: bench/projection.py)."""
    old = open(path).read() if os.path.exists(path) else "# Benchmark report (`make bench`)\n"
    if heading in old:
        head, rest = old.split(heading, 1)
        nxt = rest.find("\n## ")
        tail = rest[nxt + 1:] if nxt >= 0 else ""
        new = head + "\n".join(lines) + ("\n" + tail if tail else "")
    else:
        new = old.rstrip("\n") + "\n\n" + "\n".join(lines)
    with open(path, "w") as f:
        f.write(new.rstrip("\n") + "\n")
