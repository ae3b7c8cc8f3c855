"""The ``otas-logs tune`` web server: Flask on 127.0.0.1, the page from ``static/``, a small JSON API.

- ``GET /api/info``: the sample (frame count, sizes, stamps), the preset's prompt defaults, whether
  refinement is available and why not;
- ``GET /api/frame/<i>.jpg``: a sample frame's colour image (encoded once);
- ``POST /api/masks``: the page's classes -> one RGBA PNG per frame, per-class coverage, timings;
- ``POST /api/save``: the classes written as the ``--classes`` file named on the command line.

Every request passes :func:`otas_logs.tune.guard.check_request` first (Host, Origin, the session's
token); bodies are read by :func:`otas_logs.tune.guard.read_json`. Flask is imported when the app is
made, never at import time.
"""

from __future__ import annotations

import base64
import threading
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from otas_logs.errors import OtasError, UsageError
from otas_logs.stages.prompting import PALETTE
from otas_logs.tune import guard
from otas_logs.tune.images import composite_png, frame_jpeg
from otas_logs.tune.session import TuneSession
from otas_logs.tune.state import TuneState, save_classes, state_from_json, state_to_json

if TYPE_CHECKING:
    from flask import Flask

__all__ = ["HOST", "TuneServer", "create_app"]

HOST = "127.0.0.1"  # the page writes files: never reachable from another machine
STATIC = Path(__file__).resolve().parent / "static"
TOKEN_KEY = "OTAS_TUNE_TOKEN"  # app.config: the session's token, for TuneServer.url


def create_app(
    session: TuneSession,
    *,
    out: Path,
    overwrite: bool = False,
    warning: str = "",
    token: str | None = None,
    initial: TuneState | None = None,
) -> Flask:
    """The page and its API over ``session``; saving writes ``out`` (replacing a file only with
    ``overwrite``, or one this app wrote itself). ``warning`` is shown as a banner over the page
    (random weights: the masks are not results). Requests must carry ``token`` (default: a new
    random one, in ``app.config[TOKEN_KEY]``); ``initial``: the classes the page opens with (the
    annotated log's own; none: one empty class)."""
    from flask import Flask, Response, jsonify, request  # noqa: PLC0415

    app = Flask("otas_logs.tune", static_folder=str(STATIC), static_url_path="/static")
    app.config[TOKEN_KEY] = token = token or guard.new_token()
    # a body sent without a length is read up to one byte over the limit, to be seen to be over
    app.config["MAX_CONTENT_LENGTH"] = guard.MAX_BODY + 1
    jpegs: dict[int, bytes] = {}
    saved = {"ours": False}  # after the first save, saving again replaces our own file
    save_lock = threading.Lock()

    @app.before_request
    def _guard() -> None:
        guard.check_request(request, token)

    @app.errorhandler(OtasError)
    def _otas_error(err: OtasError) -> Any:
        status = err.status if isinstance(err, guard.RequestRefused) else 400
        if request.path.startswith("/api/"):
            return jsonify(error=str(err)), status
        return Response(f"{status}: {err}\n", status, mimetype="text/plain")

    @app.get("/")
    def _index() -> Any:
        return app.send_static_file("index.html")

    @app.get("/api/info")
    def _info() -> Any:

        p = session.preset.prompts
        return jsonify(
            source=session.source.name if session.source is not None else "",
            warning=warning,
            frames=[
                {"stamp_ns": f.stamp_ns, "width": f.image_size[0], "height": f.image_size[1]}
                for f in session.frames
            ],
            normalization=p.normalization,
            threshold=p.mode_threshold,
            template=p.template,
            palette=[list(c) for c in PALETTE],
            refine=session.can_refine,
            refine_unavailable=session.refine_unavailable,
            out=str(out),
            initial=state_to_json(initial or TuneState((), ())),
        )

    @app.get("/api/frame/<int:index>.jpg")
    def _frame(index: int) -> Any:
        if not 0 <= index < len(session.frames):
            raise UsageError(f"frame {index}: the sample has {len(session.frames)} frames")
        if index not in jpegs:
            jpegs[index] = frame_jpeg(session.frames[index])
        return Response(jpegs[index], mimetype="image/jpeg", headers={"Cache-Control": "max-age=3600"})

    @app.post("/api/masks")
    def _masks() -> Any:
        body = guard.read_json(request)
        refine = body.get("refine")
        if refine is not None and (type(refine) is not int or not 0 <= refine < len(session.frames)):
            raise UsageError(f"refine: a frame index below {len(session.frames)}, got {refine!r}")
        result = session.masks(state_from_json(body), refine=refine)
        start = time.perf_counter()
        masks = [
            "data:image/png;base64," + base64.b64encode(composite_png(lab, result.colors)).decode()
            for lab in result.labels
        ]
        encode_ms = (time.perf_counter() - start) * 1e3
        return jsonify(
            masks=masks,
            coverage=result.coverage,
            colors=[list(c) for c in result.colors],
            compute_ms=round(result.compute_ms, 2),
            encode_ms=round(encode_ms, 2),
            refined=result.refined,
        )

    @app.post("/api/save")
    def _save() -> Any:
        state = state_from_json(guard.read_json(request))
        inputs = [session.source] if session.source is not None else []
        with save_lock:
            path = save_classes(
                state, session.preset, out, inputs=inputs, overwrite=overwrite or saved["ours"]
            )
            saved["ours"] = True
        return jsonify(saved=str(path), classes=len(state.classes))

    return app


class TuneServer:
    """A threaded WSGI server for the app on 127.0.0.1; ``port`` 0 picks a free one."""

    def __init__(self, app: Flask, port: int = 0) -> None:
        from werkzeug.serving import make_server  # noqa: PLC0415

        try:
            self._server = make_server(HOST, port, app, threaded=True)
        except OSError as err:  # in use, or a privileged port
            raise UsageError(
                f"`port` {port}: cannot listen on {HOST}:{port} ({err.strerror or err})"
            ) from err
        self.port = int(self._server.server_port)
        self._token = str(app.config[TOKEN_KEY])
        self._thread: threading.Thread | None = None

    @property
    def url(self) -> str:
        """The page's URL with the session's token: the one way in."""
        return f"http://{HOST}:{self.port}/?{guard.TOKEN_PARAM}={self._token}"

    def serve_forever(self) -> None:
        """Serve in this thread until interrupted (Ctrl-C, SIGTERM) or :meth:`stop` from another."""
        try:
            self._server.serve_forever()
        finally:
            self._server.server_close()

    def start(self) -> TuneServer:
        """Serve from a daemon thread (tests, notebooks); :meth:`stop` ends it."""
        self._thread = threading.Thread(target=self.serve_forever, name="otas-tune", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._server.shutdown()
        if self._thread is not None:
            self._thread.join(timeout=10)
