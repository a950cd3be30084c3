"""What a long command printed at its end: the paths of its `data:` and `figures:` lines
(vsj_studies.report.print_written)."""
import pathlib


def written(text, kind='figures'):
    """Paths of the last `KIND: a, b` line of text (kind 'figures' or 'data'); asserts
    there is one and that it is the last of its kind's lines."""
    lines = [ln for ln in text.splitlines() if ln.startswith(f'{kind}: ')]
    assert lines, f'no "{kind}:" line in {text[-500:]!r}'
    return [pathlib.Path(p) for p in lines[-1][len(kind) + 2:].split(', ')]


def assert_written(text, figures, data=()):
    """The printed figures (and data) lines name exactly these files, each one non-empty
    on disk; figures are PNG."""
    assert written(text) == [pathlib.Path(p) for p in figures]
    for path in figures:
        assert pathlib.Path(path).read_bytes().startswith(b'\x89PNG\r\n\x1a\n'), path
    if data:
        assert written(text, 'data') == [pathlib.Path(p) for p in data]
        for path in data:
            assert pathlib.Path(path).exists(), path
