"""The dashboard's one page, shipped as package data (``page.html`` beside this module)."""

from functools import lru_cache
from importlib import resources

PAGE = "page.html"


@lru_cache(maxsize=1)
def page_html() -> str:
    """Return the page's HTML (scripts and styles inline: nothing fetched from elsewhere)."""
    return resources.files(__package__).joinpath(PAGE).read_text(encoding="utf-8")
