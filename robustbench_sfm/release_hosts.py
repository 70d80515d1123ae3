"""How the hosts the field publishes weights on hand a file to a program (downloads.py asks here).

- **Google Drive**: a share link (`drive.google.com/file/d/ID/view`, `open?id=ID`, `uc?id=ID`) is not the file;
  its download URL is `drive.usercontent.google.com/download?id=ID&export=download`. For a file too large to be
  virus-scanned, that URL answers with an HTML page whose form must be submitted (its hidden fields: id, export,
  confirm, uuid) to get the bytes: `confirmation` reads that form.
- **Nextcloud / ownCloud** share links (`.../s/TOKEN`, e.g. surfdrive for Lite-Mono): the file is at
  `.../s/TOKEN/download`.
- S3, GCS, raw GitHub and Hugging Face (`/resolve/`) URLs are files already.

Written by hand because no maintained library does this without its own download stack (gdown pulls requests
and beautifulsoup and has no resume-with-validator; rbsfm's downloads.py resumes and verifies every file the
same way whatever its host).
"""
from __future__ import annotations

import re
from html.parser import HTMLParser
from urllib.parse import parse_qs, urlencode, urljoin, urlsplit

DRIVE_HOSTS = ("drive.google.com", "docs.google.com", "drive.usercontent.google.com")
DRIVE_DOWNLOAD = "https://drive.usercontent.google.com/download"
_DRIVE_PATH = re.compile(r"^/file/d/([^/]+)")


def drive_id(url: str) -> str | None:
    """The file id of a Google Drive link, or None for any other URL."""
    parts = urlsplit(url)
    if parts.hostname not in DRIVE_HOSTS:
        return None
    m = _DRIVE_PATH.match(parts.path)
    if m:
        return m.group(1)
    ids = parse_qs(parts.query).get("id")
    return ids[0] if ids else None


def direct_url(url: str) -> str:
    """The URL that serves the file a share link names (the link itself for hosts that serve files)."""
    file_id = drive_id(url)
    if file_id is not None:
        return f"{DRIVE_DOWNLOAD}?{urlencode({'id': file_id, 'export': 'download'})}"
    parts = urlsplit(url)
    if re.search(r"/s/[A-Za-z0-9]+/?$", parts.path):  # a Nextcloud share (.../index.php/s/TOKEN)
        return url.split("?")[0].rstrip("/") + "/download"
    return url


def is_drive(url: str) -> bool:
    return urlsplit(url).hostname in DRIVE_HOSTS


class _Form(HTMLParser):
    def __init__(self):
        super().__init__()
        self.action, self.fields, self._inside = None, {}, False

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "form" and self.action is None:
            self.action, self._inside = a.get("action"), True
        elif tag == "input" and self._inside and a.get("name"):
            self.fields[a["name"]] = a.get("value") or ""

    def handle_endtag(self, tag):
        if tag == "form":
            self._inside = False


def confirmation(page: str, url: str) -> str | None:
    """The URL that confirms a Google Drive download from its "can't scan this file" page, or None when
    the page is not that (a quota or permission page: the caller names the file and the URL)."""
    form = _Form()
    form.feed(page)
    if not form.action or "confirm" not in form.fields:
        return None
    return f"{urljoin(url, form.action)}?{urlencode(form.fields)}"
