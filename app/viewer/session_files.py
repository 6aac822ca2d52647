"""The page's session files: saving the current state as a session and reopening one in the same
server, both only under the folders the page may use (app.viewer.reach). A part of `Viewer`."""

from __future__ import annotations

from pathlib import Path

from app.session import Session, session_of, write_session
from app.viewer.workers import FrameReader
from slam.core.errors import InputError


class SessionFiles:
    """Viewer's save_session and open_session (the GUI's "Save session" and "Open session"); the
    viewer's parts they use (state, reach, gui, scene, reader, player, lock) are its own."""

    def save_session(self, path: Path) -> Session | None:
        try:
            path = self.reach.path(path, "session file")
            with self.lock:
                session = session_of(self.state, self.source, self.layers, self.title, self.description)
                write_session(session, path)
        except (InputError, OSError) as e:
            self.gui.file_status.content = f"**not saved:** {e}"
            return None
        self.gui.file_status.content = f"saved {path}"
        return session

    def open_session(self, path: Path) -> Session | None:
        """Reopen a saved session in this server: its sequence, parameters, model, bookmarks, frame, title
        and description."""
        from app.session import open_session

        self.gui.file_status.content = f"_opening {path}…_"
        try:
            path = self.reach.path(path, "session file")
            state, session = open_session(path, cache_dir=self.state.cache_dir)
        except (InputError, OSError) as e:
            self.gui.file_status.content = f"**not opened:** {e}"
            return None
        with self.lock:
            self.state, self.source, self.session_file = state, session.sequence, path
            self.reader.close()
            self.reader = FrameReader(state.sequence)
            self.player.ahead = self.reader.ahead
            self.selection.id, self.bookmarked = None, None
            self.gui.show_state(state, session.layers, self.layers)
            self.set_meta(session.title, session.description)
            self.gui.show_landmark(None)
            self.scene.clear_labels()
            with self.server.atomic():
                self.scene.draw_static(state)
            self.gui.show_bookmarks(state)
            self.gui.show_ate(state)
            self.gui.tuning_status.content = ""
            self.show(state.frame, force=True)
        self._update_correction()
        self._prepare_live()
        self.gui.file_status.content = f"opened {path}"
        return session
