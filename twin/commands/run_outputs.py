"""What the commands that run and draw do with their ``--out`` directory after the work: stale files, videos.

Apart from :mod:`twin.commands.common` (the options, which every command's parser needs) because
these need the figures' and the renderer's modules, which only the commands that draw load.
"""

from __future__ import annotations

from twin.core.outputs import remove_stale, stale_note
from twin.present.playback import render_recording
from twin.present.plots import FIGURE_KINDS
from twin.present.progress import Progress


def clear_stale(out, written, files=()) -> None:
    """After a command has written its outputs to ``out``: remove what an earlier run of it left there
    and this one did not write (the paper's figures and ``files``), and say so.

    The policy of every command with an ``--out`` directory: the directory is new, empty or the same
    command's (:func:`twin.core.outputs.out_dir` with ``owner`` refuses any other); what the command
    owns in it is replaced, and owned files this run did not write are removed once it has finished
    (docs/cli.md). Other files are never touched.
    """
    note = stale_note(remove_stale(out, [f"{k}.png" for k in FIGURE_KINDS] + list(files), written))
    if note:
        print(note)


def write_video(recording, path, quiet: bool = False):
    """Replay ``recording`` into the MP4 ``path`` with a progress bar; returns the path."""
    bars = []

    def progress(done, total):
        if not bars:
            bars.append(Progress(total, f"video {path}", enabled=not quiet))
        bars[0].update(done)

    try:
        return render_recording(recording, path, ghost=True, progress=progress)
    finally:
        for bar in bars:
            bar.close()
