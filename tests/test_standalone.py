"""The repository stands alone: it cites only files inside itself, and its links resolve.

* No tracked file except CHANGELOG.md names the folder outside the repository or cites the
  items of the notes kept there (`FORBIDDEN`). The interface is docs/contract.md, the
  findings on the paper are sections of docs/findings.md.
* Every relative markdown link in README.md and docs/*.md points to an existing file, and
  a `#anchor` to a heading of that file (GitHub's anchor rules).
"""
import pathlib
import re
import subprocess

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
# Spelled in pieces so that this file does not match itself (nor a grep for them).
FORBIDDEN = ('../' + 'shared', 'NO' + 'TES item')
ALLOWED = {'CHANGELOG.md'}          # history may name what was cited before
SKIP_DIRS = {'.git', '.venv', 'runs'}


def tracked_files(root=ROOT):
    """Files tracked by git (the tree without .git, .venv and runs when git is absent)."""
    try:
        out = subprocess.run(['git', 'ls-files', '-z'], cwd=root, capture_output=True,
                             check=True).stdout
        return sorted(p for p in out.decode().split('\0') if p)
    except (OSError, subprocess.CalledProcessError):
        return sorted(p.relative_to(root).as_posix() for p in root.rglob('*')
                      if p.is_file() and not SKIP_DIRS & set(p.relative_to(root).parts))


def forbidden_citations(root=ROOT, files=None):
    """[(path, line number, line)] of every forbidden citation outside ALLOWED."""
    hits = []
    for rel in tracked_files(root) if files is None else files:
        if rel in ALLOWED:
            continue
        path = root / rel
        try:
            text = path.read_text(encoding='utf-8')
        except (UnicodeDecodeError, FileNotFoundError, IsADirectoryError):
            continue                    # binary files, or deleted but still in the index
        for n, line in enumerate(text.splitlines(), 1):
            if any(f in line for f in FORBIDDEN):
                hits.append((rel, n, line.strip()))
    return hits


def test_no_file_cites_outside_the_repository():
    hits = forbidden_citations()
    assert not hits, 'citations outside the repository:\n' + '\n'.join(
        f'{p}:{n}: {line}' for p, n, line in hits)


def test_the_citation_check_can_fail(tmp_path):
    (tmp_path / 'module.py').write_text('"""See ' + FORBIDDEN[0] + '/spec.md."""\n')
    (tmp_path / 'notes.md').write_text('As ' + FORBIDDEN[1] + ' 4 says.\n')
    (tmp_path / 'CHANGELOG.md').write_text('Was ' + FORBIDDEN[1] + ' 4.\n')
    hits = forbidden_citations(tmp_path, ['module.py', 'notes.md', 'CHANGELOG.md'])
    assert [(p, n) for p, n, _ in hits] == [('module.py', 1), ('notes.md', 1)]


# --- markdown links ---------------------------------------------------------------------------
LINK = re.compile(r'(?<!!)\[[^\]]*\]\(([^)\s]+)\)')
FENCE = re.compile(r'^\s*(```|~~~)')


def _prose_lines(text):
    """The lines outside fenced code blocks."""
    inside = False
    for line in text.splitlines():
        if FENCE.match(line):
            inside = not inside
            continue
        if not inside:
            yield line


def slug(heading):
    """GitHub's anchor of a heading: lower case, markup and punctuation dropped (letters,
    digits, '_' and '-' kept), spaces to '-'."""
    text = re.sub(r'`|\*\*|\[([^\]]*)\]\([^)]*\)', r'\1', heading.strip().lower())
    text = re.sub(r'[^\w\- ]', '', text)
    return text.replace(' ', '-')


def anchors(path):
    seen, out = {}, set()
    for line in _prose_lines(path.read_text(encoding='utf-8')):
        m = re.match(r'#{1,6}\s+(.*?)\s*#*\s*$', line)
        if not m:
            continue
        base = slug(m.group(1))
        n = seen.get(base, 0)
        seen[base] = n + 1
        out.add(base if n == 0 else f'{base}-{n}')
    return out


def markdown_pages(root=ROOT):
    return [root / 'README.md'] + sorted((root / 'docs').glob('*.md'))


def broken_links(pages):
    """[(page, target, reason)] of relative links that do not resolve."""
    broken = []
    for page in pages:
        code_spans = re.compile(r'`[^`]*`')
        for line in _prose_lines(page.read_text(encoding='utf-8')):
            for target in LINK.findall(code_spans.sub('', line)):
                if re.match(r'[a-z][a-z0-9+.-]*:', target):          # http:, mailto:, ...
                    continue
                file_part, _, anchor = target.partition('#')
                dest = (page.parent / file_part).resolve() if file_part else page
                if not dest.exists():
                    broken.append((page.name, target, 'no such file'))
                elif anchor and dest.suffix == '.md' and anchor not in anchors(dest):
                    broken.append((page.name, target, 'no such heading'))
    return broken


def test_relative_markdown_links_resolve():
    broken = broken_links(markdown_pages())
    assert not broken, 'broken links:\n' + '\n'.join(f'{p}: {t} ({r})' for p, t, r in broken)


def test_the_link_check_can_fail(tmp_path):
    (tmp_path / 'a.md').write_text('# Title\n\n## Two words\n\n[ok](a.md#two-words) '
                                   '[self](#title) [gone](b.md) [bad](a.md#three)\n'
                                   '```\n[in code](nowhere.md)\n```\n')
    assert broken_links([tmp_path / 'a.md']) == [('a.md', 'b.md', 'no such file'),
                                                 ('a.md', 'a.md#three', 'no such heading')]


@pytest.mark.parametrize('heading, anchor', [
    ("The paper's claims, one by one", 'the-papers-claims-one-by-one'),
    ('Stiffness at x(0)', 'stiffness-at-x0'),
    ('Typo in e_vk', 'typo-in-e_vk'),
    ('Integral extension (not the paper)', 'integral-extension-not-the-paper'),
    ('`vsj-loop`: simulator and controller in one process',
     'vsj-loop-simulator-and-controller-in-one-process'),
])
def test_slug_follows_github(heading, anchor):
    assert slug(heading) == anchor
