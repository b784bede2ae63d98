"""mkdocs hook: publish the figures under results/ with the site.

The pages link a figure as `../results/NAME.png` (relative to docs/, so the link also works on
GitHub). mkdocs only serves files under docs/, so this hook adds results/**/*.png to the site under
`results/` and rewrites such links to point there.
"""

from __future__ import annotations

import posixpath
import re
from pathlib import Path

from mkdocs.structure.files import File

ROOT = Path(__file__).resolve().parent.parent
LINK = re.compile(r"(\]\()([^)\s]+\.png)(\))")


def on_files(files, config):
    for path in sorted((ROOT / "results").rglob("*.png")):
        files.append(File(str(path.relative_to(ROOT)), src_dir=str(ROOT), dest_dir=config["site_dir"],
                          use_directory_urls=config["use_directory_urls"]))
    return files


def on_page_markdown(markdown, page, config, files):
    """Turn a link from docs/PAGE to ../results/X into one from the site's PAGE to results/X."""
    folder = posixpath.dirname(page.file.src_uri)

    def move(match):
        target = posixpath.normpath(posixpath.join("docs", folder, match.group(2)))
        if not target.startswith("results/"):
            return match.group(0)
        return match.group(1) + posixpath.relpath(target, folder or ".") + match.group(3)
    return LINK.sub(move, markdown)
