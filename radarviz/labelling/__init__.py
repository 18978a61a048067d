"""Label editing, GUI-free: what an edit is (edits), its record and bounds (records), the track records
(tracks: copy, keyframes, interpolation, merge, split), which edits change nothing (noop), the journal that
stores them (journal), predictions accepted as labels (accept) and the corrected labels written out
(export). The panels in radarviz.panels draw and drive these; nothing here imports viser."""
