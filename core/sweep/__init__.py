"""Parameter sweeps over a whole sequence: which value of a threshold is best, and by how much.

``core.sweep.params`` names the parameters and the stage each feeds; ``core.sweep.engine`` runs a
sweep from cached stages (a score-threshold sweep reuses the network output); ``core.sweep.output``
writes and reads the ``radarviz-sweep/1`` folder (``radarviz sweep``); ``core.sweep.curves`` turns a
record into the curves plotted by the folder's PNG and the app's sweep panel.
"""

from core.sweep.engine import Cancelled, FrameCache, base_pass, best_of, sweep
from core.sweep.output import FORMAT, plot_sweep, read_sweep, sweep_record, write_sweep_dir
from core.sweep.params import PARAMS, Param, config_with, param, parse_values, value_of

__all__ = ["Cancelled", "FrameCache", "base_pass", "best_of", "sweep", "FORMAT", "plot_sweep", "read_sweep",
           "sweep_record", "write_sweep_dir", "PARAMS", "Param", "config_with", "param", "parse_values",
           "value_of"]
