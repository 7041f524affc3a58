"""What one client may make the server hold or print: message size, uploads, the share tunnel, log lines.

viser 1.1.1 (pinned) leaves these open, so the studio closes them where it can reach:
- Websocket messages: viser asks `websockets` for 50 MiB a message; `MAX_MESSAGE_BYTES` is what the page
  needs (an upload part is 512 KiB, `UploadButton.tsx` chunkSize; every other message is small). A larger
  message closes that connection (1009, message too big) before it is held.
- Uploads: viser buffers every part of a transfer until the last arrives, whatever its declared size, and only
  then hands the file to the studio (`params_io.MAX_UPLOAD_BYTES`, 1 MiB). `refuse_large_uploads` drops a
  transfer at its start when its declared size or part count is beyond that limit, so its parts are ignored
  (viser drops parts of a transfer it does not know) and at most `MAX_UPLOAD_PARTS` parts of one message each
  are ever held per transfer.
- The share tunnel: viser answers a page's ShareUrlRequest whether or not the button is shown; without
  `--share` `refuse_share_requests` removes that handler, so no page can open the public tunnel.
- Log lines: viser casts a GUI value with `float(value)` and friends; the error, raised on the event loop,
  reaches the log with the value in it (a 1 MB string a time). `ShortLogLines` cuts every record of the
  loggers that carry them to `MAX_LOG_LINE` characters, traceback included.

Not closed: a client can still send many small messages (viser has no rate limit), and a transfer held until
its client disconnects costs up to MAX_UPLOAD_PARTS x MAX_MESSAGE_BYTES.
"""

from __future__ import annotations

import logging
import math
from typing import Any

from app.studio.params_io import MAX_UPLOAD_BYTES

MAX_MESSAGE_BYTES = 1 << 20  # one upload part of 512 KiB plus msgpack framing, with room to spare
VISER_UPLOAD_PART_BYTES = 512 * 1024  # viser's client/src/components/UploadButton.tsx: chunkSize
MAX_UPLOAD_PARTS = math.ceil(MAX_UPLOAD_BYTES / VISER_UPLOAD_PART_BYTES)
MAX_LOG_LINE = 2000  # characters of one log record, its traceback included
# The loggers viser's errors reach: asyncio (a failed task), websockets (a failed connection handler), viser.
NOISY_LOGGERS = ("asyncio", "websockets", "websockets.server", "viser")


def refuse_large_uploads(server: Any, notify: Any = None) -> None:
    """Drop at its start every upload whose declared size or part count is beyond the studio's limit."""
    from viser import _messages

    gui = server.gui

    def check(_client_id: Any, message: Any) -> None:
        too_big = message.size_bytes > MAX_UPLOAD_BYTES or message.part_count > MAX_UPLOAD_PARTS
        if too_big and gui._current_file_upload_states.pop(message.transfer_uuid, None) is not None:
            if notify is not None:
                notify(
                    f"{str(message.filename)[:80]}: {message.size_bytes} bytes; a parameter file is at most "
                    f"{MAX_UPLOAD_BYTES} bytes (not uploaded)"
                )

    # after viser's own handler, which made the transfer's state
    server._websock_server.register_handler(_messages.FileTransferStartUpload, check)


def refuse_share_requests(server: Any) -> None:
    """No public tunnel from the page: viser's ShareUrlRequest handler is removed, a request is only logged."""
    from viser import _messages

    websock = server._websock_server
    websock.unregister_handler(_messages.ShareUrlRequest)
    websock.register_handler(
        _messages.ShareUrlRequest,
        lambda client_id, _m: logging.getLogger("prism_loc.studio").warning(
            "refused a share request from client %s: the studio was started without --share", client_id
        ),
    )


class ShortLogLines(logging.Filter):
    """Cuts a record's message and traceback to `MAX_LOG_LINE` characters: a client's hostile value is echoed by
    viser's errors, and a 1 MB string per message would fill the disk."""

    def filter(self, record: logging.LogRecord) -> bool:
        text = record.getMessage()
        if record.exc_info:
            text += "\n" + logging.Formatter().formatException(record.exc_info)
        elif record.exc_text:
            text += "\n" + record.exc_text
        if len(text) <= MAX_LOG_LINE:
            return True
        cut = len(text) - MAX_LOG_LINE
        text = f"{text[: MAX_LOG_LINE // 2]} ... [{cut} characters cut] ... {text[-MAX_LOG_LINE // 2 :]}"
        record.msg, record.args, record.exc_info, record.exc_text = text, None, None, None
        return True


def install_short_log_lines() -> None:
    """ShortLogLines on each of NOISY_LOGGERS, once (a filter applies to the records of its own logger)."""
    for name in NOISY_LOGGERS:
        logger = logging.getLogger(name)
        if not any(isinstance(f, ShortLogLines) for f in logger.filters):
            logger.addFilter(ShortLogLines())
