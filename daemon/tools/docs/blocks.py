"""Generated blocks inside hand-written Markdown: ``<!-- name:begin -->`` ... ``<!-- name:end -->``.

Pure text functions: the block's content is everything between the two markers but the newline
after the first and before the second; the rest of the document is kept byte for byte.
"""

from __future__ import annotations


def _markers(name: str) -> tuple[str, str]:
    return f"<!-- {name}:begin -->", f"<!-- {name}:end -->"


def read_block(doc: str, name: str) -> str:
    """The content of block ``name`` of ``doc``; ValueError if the markers are missing."""
    begin, end = _markers(name)
    _, found, rest = doc.partition(begin)
    text, found_end, _ = rest.partition(end)
    if not (found and found_end):
        raise ValueError(f"no {begin} ... {end} block")
    return text.removeprefix("\n").removesuffix("\n")


def with_block(doc: str, name: str, text: str) -> str:
    """``doc`` with block ``name`` holding ``text``; ValueError if the markers are missing."""
    begin, end = _markers(name)
    head, found, rest = doc.partition(begin)
    _, found_end, tail = rest.partition(end)
    if not (found and found_end):
        raise ValueError(f"no {begin} ... {end} block")
    return f"{head}{begin}\n{text}\n{end}{tail}"
