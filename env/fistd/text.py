"""Docstrings as terminal text: ``--help`` shows what a docstring says without its reST markup."""

from __future__ import annotations

import re


def plain(doc: str | None) -> str:
    """``code`` and `code` as 'code', :func:`name` / :mod:`name` as 'name'."""
    text = doc or ""
    text = re.sub(r":[a-z]+:`~?([^`]+)`", r"'\1'", text)
    text = re.sub(r"``([^`]+)``", r"'\1'", text)
    return re.sub(r"`([^`]+)`", r"'\1'", text)
