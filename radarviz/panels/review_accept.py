"""Accepting the Review tab's predictions as labels: the selected row's box, every unlabelled
prediction of the frame shown above a score, or the row's prediction followed along its track (frame
indices; boxes in the rig frame at the frame time). Each accept is an ordinary journaled add edit
(:mod:`radarviz.labelling.accept`).
"""

from __future__ import annotations

from core.review.accept import Accepted, follow_prediction, unlabelled_predictions
from core.types import CLASS_NAMES
from radarviz.labelling.accept import accept

__all__ = ["AcceptingMixin"]


class AcceptingMixin:
    """The accept buttons of :class:`radarviz.panels.review.ReviewPanel` (uses its ``app``, ``store``,
    ``cache``, ``selected``, ``_key``, ``server``, ``md_accept``, ``num_min_score`` and ``num_track``)."""

    def _selected_box(self) -> Accepted | None:
        it = self.selected
        if it is None or it.box is None or it.key is not None:
            return None
        c, s, yaw = it.box
        return Accepted(it.frame, tuple(c), tuple(s), float(yaw), CLASS_NAMES.index(it.cls), float(it.score))

    def _report(self, done, refused, what: str, client=None) -> None:
        text = f"accepted {len(done)} {what} as label{'s' if len(done) != 1 else ''}"
        if done:
            text += f" (journal #{self.store.journal.next_seq - 1}; Undo in the Labels tab takes back one)"
        if refused:
            text += "; refused: " + "; ".join(refused[:3])
        self.md_accept.content = text
        if refused and not done:
            self._notify(client, "Accept refused", "; ".join(refused[:3]))

    def _notify(self, client, title: str, body: str) -> None:
        clients = [client] if client is not None else list(self.server.get_clients().values())
        for c in clients:
            try:
                c.add_notification(title, body, color="red", auto_close_seconds=8.0)
            except Exception:
                pass

    def accept_row(self, event=None) -> list:
        """The selected row's prediction (a row without a label) as one label."""
        a = self._selected_box()
        if a is None:
            self._notify(getattr(event, "client", None), "Nothing to accept",
                         "pick a row without a label (unlabelled prediction or track gap) first")
            return []
        done, refused = accept(self.store, [a])
        self._report(done, refused, "prediction", getattr(event, "client", None))
        return done

    def accept_all(self, event=None) -> list:
        """Every unlabelled prediction of the frame shown with score >= Min score."""
        r = self.app.last_result
        if r is None or r.net is None:
            self._notify(getattr(event, "client", None), "Nothing to accept", "no predictions in this frame")
            return []
        labels = self.store.corrected(r.index).boxes
        boxes = unlabelled_predictions(r.index, r.net.candidates, labels, float(self.num_min_score.value))
        done, refused = accept(self.store, boxes)
        self._report(done, refused, f"prediction{'s' if len(boxes) != 1 else ''} of frame {r.index}",
                     getattr(event, "client", None))
        return done

    def accept_track(self, event=None) -> list:
        """The selected row's prediction and the same object's predictions over the next N frames."""
        a = self._selected_box()
        if a is None or self._key is None:
            self._notify(getattr(event, "client", None), "Nothing to accept",
                         "pick a row without a label (unlabelled prediction or track gap) first")
            return []
        n = int(self.num_track.value or 0)
        stop = max(0, min(len(self.app.pipeline) - 1, a.frame + n))
        key = self._key

        def stage(i: int):
            st = self.cache.peek(key, i)
            if st is None:
                return None
            return st.candidates, self.store.corrected(i).boxes, st.world_from_rig

        boxes = follow_prediction(a, stop, stage, self.app.params.config.model.score_thresholds)
        done, refused = accept(self.store, boxes)
        self._report(done, refused, f"predictions along the track (frames {boxes[0].frame}-{boxes[-1].frame})",
                     getattr(event, "client", None))
        return done
