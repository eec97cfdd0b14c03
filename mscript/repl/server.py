"""The live viewer page of the REPL: a tiny HTTP server on 127.0.0.1 only.

It serves the current page at ``/`` and its version at ``/version``; the
page polls ``/version`` and reloads itself when it changes, so the browser
tab the user opened once follows every ``play``. :meth:`ViewerServer.publish`
replaces the page (thread-safe) and returns the new version.

Never binds anything but the loopback address: a viewer of motions being
composed is nobody else's business.
"""

from __future__ import annotations

import json
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

__all__ = ["ViewerServer", "HOST"]

HOST = "127.0.0.1"

_POLL = """<script>
(function () {
  var version = %d;
  function poll() {
    fetch("/version", {cache: "no-store"}).then(function (r) { return r.json(); })
      .then(function (v) { if (v.version !== version) { location.reload(); } })
      .catch(function () {}).then(function () { setTimeout(poll, 400); });
  }
  setTimeout(poll, 400);
})();
</script>"""

_WAITING = """<!doctype html><html><head><meta charset="utf-8"><title>mscript repl</title></head>
<body style="font-family: sans-serif; margin: 2em"><h1>mscript repl</h1>
<p>Nothing played yet: type <code>play NAME</code> in the REPL.</p></body></html>"""


class ViewerServer:
    """Serves one page that updates in place; see the module documentation.

    Args:
        port: the TCP port on 127.0.0.1; 0 picks a free one.
    """

    def __init__(self, port: int = 0) -> None:
        self._lock = threading.Lock()
        self.version = 0
        self._page = self._with_poll(_WAITING, 0)
        server = self

        class Handler(BaseHTTPRequestHandler):
            def do_GET(self):  # noqa: N802 - http.server's name
                path = self.path.split("?", 1)[0]
                if path == "/version":
                    with server._lock:
                        body = json.dumps({"version": server.version}).encode()
                    ctype = "application/json"
                elif path in ("/", "/index.html"):
                    with server._lock:
                        body = server._page
                    ctype = "text/html; charset=utf-8"
                else:
                    self.send_error(404)
                    return
                self.send_response(200)
                self.send_header("Content-Type", ctype)
                self.send_header("Content-Length", str(len(body)))
                self.send_header("Cache-Control", "no-store")
                self.end_headers()
                self.wfile.write(body)

            def log_message(self, *args):  # quiet: the REPL owns the terminal
                pass

        self._httpd = ThreadingHTTPServer((HOST, port), Handler)
        self._httpd.daemon_threads = True
        self.port = self._httpd.server_address[1]
        self._thread = threading.Thread(target=self._httpd.serve_forever, name="mscript-viewer",
                                        daemon=True)
        self._thread.start()

    @property
    def url(self) -> str:
        return f"http://{HOST}:{self.port}/"

    @staticmethod
    def _with_poll(html: str, version: int) -> bytes:
        snippet = _POLL % version
        low = html.lower()
        i = low.rfind("</body>")
        page = html[:i] + snippet + html[i:] if i >= 0 else html + snippet
        return page.encode("utf-8")

    def publish(self, html: str) -> int:
        """Serve ``html`` from now on; returns its version."""
        with self._lock:
            version = self.version + 1
            self._page = self._with_poll(html, version)
            self.version = version
        return version

    def publish_if(self, html: str, version: int) -> int | None:
        """Replace the page only if it is still at ``version`` (nothing newer
        was published meanwhile); returns the new version, or None."""
        with self._lock:
            if self.version != version:
                return None
            self._page = self._with_poll(html, version + 1)
            self.version = version + 1
            return self.version

    def close(self) -> None:
        self._httpd.shutdown()
        self._httpd.server_close()
