"""mkdocs hook: README.md is the site's front page (index.md), its links made relative to docs/.

README.md stays the one copy (it is also the package's long description); this adds it to the
build as ``index.md`` with ``](docs/x.md)`` links rewritten to ``](x.md)``.
"""

from __future__ import annotations

import re
from pathlib import Path

from mkdocs.structure.files import File


def on_files(files, config):
    readme = Path(config["config_file_path"]).parent / "README.md"
    text = re.sub(r"\]\(docs/", "](", readme.read_text(encoding="utf-8"))
    files.append(File.generated(config, "index.md", content=text))
    return files
