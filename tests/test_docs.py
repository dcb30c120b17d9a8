"""The docs are reference pages and results are artifacts: checks on every Markdown file the repository tracks.

- No page outside ``docs/results/`` carries the date of a run (dated measurements live in
  ``docs/results/YYYY-MM-DD-topic/``, and a page points there instead).
- Every relative link and image in every ``.md`` file resolves: the file exists, and an ``#anchor`` names a
  heading of the page it points to (GitHub's heading slugs).
- Results folders are named ``YYYY-MM-DD-topic`` and each says how it was produced (a README.md).
- The README stays a front door, not a manual.
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path
from urllib.parse import unquote


ROOT = Path(__file__).resolve().parents[1]
RESULTS = "docs/results/"

# A run's date: ISO (2026-12-24) or written out (24 Dec, Dec 24, 24 December 2026).
_MONTHS = (r"(?:Jan(?:uary)?|Feb(?:ruary)?|Mar(?:ch)?|Apr(?:il)?|May|June?|July?|Aug(?:ust)?"
           r"|Sep(?:t(?:ember)?)?|Oct(?:ober)?|Nov(?:ember)?|Dec(?:ember)?)\b")
DATE = re.compile(rf"\b\d{{4}}-\d{{2}}-\d{{2}}\b|\b\d{{1,2}} {_MONTHS}(?: \d{{4}})?\b|\b{_MONTHS} \d{{1,2}}\b")
# A path into the results folders names its date (that is where a page must point), and a web address may hold
# one: neither is the date of a run on the page.
RESULTS_PATH = re.compile(r"(?:\.\./)*(?:docs/)?results/\d{4}-\d{2}-\d{2}-[\w.-]+/?[\w./-]*|https?://\S+")
LINK = re.compile(r"!?\[(?:[^\[\]]|\[[^\]]*\])*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
HTML_SRC = re.compile(r"""<(?:img|a)\b[^>]*?\b(?:src|href)\s*=\s*["']([^"']+)["']""", re.I)
FENCE = re.compile(r"^(```|~~~)")


def tracked_markdown() -> list[str]:
    """The repository's Markdown files (tracked, or new and not ignored); a tree without git: every .md in it.
    Virtual environments and hidden folders inside the tree are not the project's pages."""
    try:
        out = subprocess.run(["git", "ls-files", "-co", "--exclude-standard", "*.md"], cwd=ROOT,
                             capture_output=True, text=True, check=True).stdout.split()
    except (OSError, subprocess.CalledProcessError):
        out = [str(p.relative_to(ROOT)) for p in ROOT.rglob("*.md")]
    return sorted(f for f in set(out) if (ROOT / f).is_file()
                  and not any(part.startswith(".") or part == "site-packages" for part in Path(f).parts))


def prose_lines(text: str):
    """(line number, line) outside fenced code blocks: a command's output in a code block is not a link."""
    fenced = False
    for n, line in enumerate(text.splitlines(), 1):
        if FENCE.match(line.lstrip()):
            fenced = not fenced
            continue
        if not fenced:
            yield n, line


def github_slug(heading: str) -> str:
    """The anchor GitHub gives a heading: markup dropped, lower case, punctuation removed, spaces as dashes."""
    text = re.sub(r"!?\[([^\]]*)\]\([^)]*\)", r"\1", heading)   # a link in a heading keeps its text
    text = re.sub(r"<[^>]+>", "", text).replace("`", "").replace("*", "").strip().lower()
    text = "".join(ch for ch in text if ch.isalnum() or ch in " -_")
    return text.replace(" ", "-")


def anchors(path: Path) -> set[str]:
    seen: dict[str, int] = {}
    out = set()
    for _, line in prose_lines(path.read_text()):
        m = re.match(r"^#{1,6}\s+(.*?)\s*#*\s*$", line)
        if not m:
            continue
        slug = github_slug(m.group(1))
        k = seen.get(slug, 0)
        seen[slug] = k + 1
        out.add(slug if k == 0 else f"{slug}-{k}")
    return out


def dates_outside_results(files: list[str]) -> list[str]:
    hits = []
    for f in files:
        if f.startswith(RESULTS):
            continue
        for n, line in enumerate((ROOT / f).read_text().splitlines(), 1):
            for m in DATE.finditer(RESULTS_PATH.sub("", line)):
                hits.append(f"{f}:{n}: {m.group(0)!r} in {line.strip()[:100]!r}")
    return hits


def broken_links(files: list[str]) -> list[str]:
    bad = []
    for f in files:
        page = ROOT / f
        for n, line in prose_lines(page.read_text()):
            line = re.sub(r"`[^`]*`", "", line)    # code spans are not links
            for target in LINK.findall(line) + HTML_SRC.findall(line):
                if re.match(r"^[a-z][a-z0-9+.-]*:", target, re.I):   # http:, https:, mailto:
                    continue
                path, _, anchor = unquote(target).partition("#")
                dest = (page.parent / path).resolve() if path else page
                if not dest.exists():
                    bad.append(f"{f}:{n}: {target} (no such file)")
                elif anchor and dest.suffix == ".md" and anchor not in anchors(dest):
                    bad.append(f"{f}:{n}: {target} (no heading #{anchor} in {dest.relative_to(ROOT)})")
    return bad


def test_the_checks_catch_what_they_are_for(tmp_path, monkeypatch):
    """The date pattern and the link check fail on a dated line and on a missing file or heading."""
    monkeypatch.setattr(sys.modules[__name__], "ROOT", tmp_path)
    (tmp_path / "docs" / "results" / "2026-12-24-x").mkdir(parents=True)
    (tmp_path / "docs" / "results" / "2026-12-24-x" / "README.md").write_text("Measured 2026-12-24.\n")
    (tmp_path / "a.md").write_text(
        "# Top\n## Two words\n"
        "Measured on 16 Dec, then on 2026-12-23.\n"
        "[ok](#two-words) [ok](docs/results/2026-12-24-x/) [gone](missing.md) [bad](#nowhere)\n"
        "![pic](docs/images/none.png) [web](https://example.org/2026-12-01)\n"
        "```\n[not a link](nothing.md) 2026-12-01\n```\n")
    files = ["a.md", "docs/results/2026-12-24-x/README.md"]
    dates = dates_outside_results(files)
    assert len(dates) == 3 and all(d.startswith("a.md:") for d in dates), dates   # 16 Dec, 2026-12-23, the fence
    links = broken_links(files)
    assert [b.split(": ", 1)[1] for b in links] == [
        "missing.md (no such file)", "#nowhere (no heading #nowhere in a.md)", "docs/images/none.png (no such file)"]


def test_no_page_outside_results_carries_a_run_date():
    hits = dates_outside_results(tracked_markdown())
    assert not hits, "dated runs belong in docs/results/YYYY-MM-DD-topic/:\n" + "\n".join(hits)


def test_every_relative_link_and_image_resolves():
    bad = broken_links(tracked_markdown())
    assert not bad, "\n".join(bad)


def test_results_folders_are_dated_and_say_how_they_were_made():
    folders = sorted(p for p in (ROOT / RESULTS).iterdir() if p.is_dir())
    assert folders
    for p in folders:
        assert re.fullmatch(r"\d{4}-\d{2}-\d{2}-[a-z0-9][a-z0-9-]*", p.name), f"{p.name}: name it YYYY-MM-DD-topic"
        assert (p / "README.md").is_file(), f"{p.name}: a results folder needs a README.md with its commands"


def test_images_live_in_one_folder():
    pngs = subprocess.run(["git", "ls-files", "-co", "--exclude-standard", "docs/*.png", "docs/*.gif",
                           "docs/*.jpg", "docs/*.svg"], cwd=ROOT, capture_output=True, text=True).stdout.split()
    stray = [p for p in pngs if not p.startswith(("docs/images/", RESULTS))]
    assert not stray, f"docs pictures belong in docs/images/ (or with their run in docs/results/): {stray}"


def test_readme_is_a_front_door():
    lines = (ROOT / "README.md").read_text().splitlines()
    assert len(lines) <= 300, f"README.md has {len(lines)} lines: move reference material into docs/"


def test_readme_scene_validates_as_printed(glaze_cli, tmp_path):
    """The scene the README shows is a scene: ``glaze validate`` accepts it as printed."""
    block = re.search(r"^## A scene\n.*?```toml\n(.*?)```", (ROOT / "README.md").read_text(), re.S | re.M)
    assert block, "README: the section 'A scene' lost its TOML example"
    (tmp_path / "scene.toml").write_text(block.group(1))
    done = glaze_cli("validate", "scene.toml", cwd=tmp_path)
    assert done.returncode == 0 and "ok" in done.stdout, done.stdout + done.stderr


def test_ci_runs_the_readmes_test_command_exactly():
    """`.ci/run` runs the README's second command, character for character (the brief's "two commands")."""
    ci = [line for line in (ROOT / ".ci" / "run").read_text().splitlines() if line.startswith("python3 -m pip")]
    assert len(ci) == 1, ".ci/run: expected one install-and-test line"
    assert ci[0] in (ROOT / "README.md").read_text().splitlines(), "README.md does not carry .ci/run's test command"
