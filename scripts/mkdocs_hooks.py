"""MkDocs hook: links from a docs page to the repository's own files (reports, scripts, tests) outside
docs/. MkDocs cannot serve those, so each becomes its repository path in code; a link to a file that does
not exist stops the build (with `--strict` as everywhere), so a report that moves breaks the docs."""

from __future__ import annotations

import posixpath
import re
from pathlib import Path

from mkdocs.exceptions import PluginError

LINK = re.compile(r"(!?)\[([^\]]*)\]\(([^)\s]+)\)")


def on_page_markdown(markdown, page, config, files):
    docs = Path(config["docs_dir"]).resolve()
    root = docs.parent
    here = (docs / page.file.src_path).parent

    def replace(match: re.Match) -> str:
        image, text, target = match.groups()
        if re.match(r"^[a-z]+:", target) or target.startswith("#"):
            return match.group(0)
        path = target.split("#", 1)[0]
        resolved = (here / path).resolve()
        if resolved.is_relative_to(docs):
            return match.group(0)  # a docs page: MkDocs checks it
        if not resolved.is_relative_to(root) or not resolved.exists():
            raise PluginError(f"{page.file.src_path}: link to {target}, which is not in the repository")
        repo_path = posixpath.join(*resolved.relative_to(root).parts)
        plain = text.strip("`")
        if image or plain == repo_path:
            return f"`{repo_path}`" if not image else f"{text} (`{repo_path}`)"
        return f"{text} (`{repo_path}`)"

    return LINK.sub(replace, markdown)
