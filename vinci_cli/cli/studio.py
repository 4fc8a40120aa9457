"""`vinci studio`: the drawing studio in the browser, and `vinci studio export`.

    vinci studio [--host 127.0.0.1] [--port 8765] [--db PATH] [--open]
    vinci studio export --db PATH -o sessions.ndjson
"""

from __future__ import annotations

import ipaddress
import json
import os
from pathlib import Path
from typing import Annotated

import typer

from vinci_cli.cli.common import console, err_console
from vinci_cli.errors import InputError, NotBuiltError

DB_HELP = "The studio database (SQLite)."
DB_DEFAULT = "$VINCI_HOME/studio.sqlite (the per-user data folder)"


def default_db() -> Path:
    env = os.environ.get("VINCI_HOME")
    if env:
        return Path(env).expanduser() / "studio.sqlite"
    import platformdirs

    return Path(platformdirs.user_data_dir("vinci")) / "studio.sqlite"


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def lan_address() -> str | None:
    """This machine's address on its local network (no packet is sent), or None."""
    import socket

    try:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.connect(("10.255.255.255", 1))
            return str(s.getsockname()[0])
    except OSError:
        return None


def _need_web() -> None:
    try:
        import fastapi  # noqa: F401
        import uvicorn  # noqa: F401
    except ImportError:
        raise NotBuiltError("vinci studio needs the web extra: pip install 'vinci[studio]'"
                            ) from None


def register(app: typer.Typer) -> None:
    studio = typer.Typer(rich_markup_mode=None, no_args_is_help=False,
                         help="Draw together with Vinci in a browser (docs/studio.md).")
    app.add_typer(studio, name="studio")

    @studio.callback(invoke_without_command=True)
    def serve(
        ctx: typer.Context,
        host: Annotated[str, typer.Option("--host", help="Address to listen on; any other "
                                          "than loopback needs the printed token.")
                        ] = "127.0.0.1",
        port: Annotated[int, typer.Option("--port", help="TCP port.")] = 8765,
        db: Annotated[Path | None, typer.Option("--db", help=DB_HELP,
                                                show_default=DB_DEFAULT)] = None,
        open_browser: Annotated[bool, typer.Option("--open", help="Open the page in the "
                                                   "default browser.")] = False,
        token: Annotated[str | None, typer.Option(
            "--token", help="Use this token instead of a random one (with a non-loopback "
            "--host).", show_default=False)] = None,
    ) -> None:
        """Serve the studio: a drawing canvas, Vinci's turns, the gallery, the exports."""
        if ctx.invoked_subcommand is not None:
            return
        if not 1 <= port <= 65535:
            raise InputError(f"--port must be in [1, 65535], got {port}")
        _need_web()
        import torch
        import uvicorn

        from vinci_cli.studio.server import LOOPBACK_HOSTS, create_app, startup_token

        # Each request samples a batch of one: one torch thread each, requests in parallel.
        torch.set_num_threads(1)

        path = db or default_db()
        if is_loopback(host) and token is None:
            key = None
        else:
            key = token or startup_token()
            if len(key) < 16:
                raise InputError("--token must be at least 16 characters")
        # On loopback without a token, only loopback Host names are answered.
        web_app = create_app(path, key, LOOPBACK_HOSTS if key is None else None)
        shown = f"[{host}]" if ":" in host else host
        url = f"http://{shown}:{port}/" + (f"?token={key}" if key else "")
        console.print(f"vinci studio on {url}  (database {path}; Ctrl-C stops it)",
                      markup=False, soft_wrap=True)
        if key:
            if host in ("0.0.0.0", "::") and (ip := lan_address()):
                console.print(f"on this network: http://{ip}:{port}/?token={key}",
                              markup=False, soft_wrap=True)
            err_console.print("note: listening beyond this machine; every request needs the "
                              "token in the URL above", markup=False)
        if open_browser:
            import threading
            import webbrowser

            # a moment after start-up, once uvicorn listens
            threading.Timer(1.0, webbrowser.open, [url]).start()
        uvicorn.run(web_app, host=host, port=port, log_level="warning")

    @studio.command("export")
    def export(
        output: Annotated[Path, typer.Option("--output", "-o", help="The .ndjson file to "
                                             "write.", show_default=False)],
        db: Annotated[Path | None, typer.Option("--db", help=DB_HELP,
                                                show_default=DB_DEFAULT)] = None,
        empty: Annotated[bool, typer.Option("--empty", help="Also write sessions with "
                                            "nothing drawn.")] = False,
    ) -> None:
        """Write every session as a Quick, Draw!-style ndjson record (`by` per stroke)."""
        from vinci_cli import fileio
        from vinci_cli.studio.store import Store

        path = db or default_db()
        if not path.is_file():
            raise InputError(f"--db {path}: no such studio database")
        if output.suffix.lower() != ".ndjson":
            raise InputError(f"-o {output}: the export is .ndjson")
        st = Store(path)
        n = 0
        with fileio.atomic_open(output, "w") as fh:
            for rec in st.export_records(empty=empty):
                fh.write(json.dumps(rec, allow_nan=False) + "\n")
                n += 1
        left = len(st.sessions(limit=10**9)) - n
        tail = f" ({left} empty session(s) left out; --empty keeps them)" if left else ""
        console.print(f"wrote {n} session(s) to {output}{tail}", markup=False, soft_wrap=True)
