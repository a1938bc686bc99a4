"""MkDocs hooks: the reference pages generated from the code, and every page's numbers rendered from
the data the tools write (``quadpend.apps.docgen``)."""

from __future__ import annotations

from mkdocs.plugins import event_priority
from mkdocs.structure.files import File

from quadpend.apps import docgen

_DATA: dict = {}


@event_priority(100)  # before mkdocstrings' on_config, which drops search paths that do not exist yet
def on_config(config):
    # mkdocstrings reads the package from this link tree (mkdocs.yml: paths); see docgen.link_tree.
    # Built first: on a fresh clone the first build would otherwise not find quadpend.sim & co.
    docgen.link_tree(docgen.REPO / "build" / "docs-src")
    return config


def on_pre_build(config) -> None:
    _DATA.clear()
    _DATA.update(docgen.data())


def on_files(files, config):
    for path, text in docgen.reference_pages().items():
        if files.get_file_from_path(path) is None:
            files.append(File.generated(config, path, content=text))
    return files


def on_page_markdown(markdown, page, config, files):
    return docgen.render(markdown, _DATA, where=page.file.src_uri)
