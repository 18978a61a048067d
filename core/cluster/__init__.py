"""Running a command's independent tasks on a Ray cluster (``--ray auto|ADDRESS|local``).

``connect`` opens (or joins) a cluster and closes what it opened; ``tasks`` runs a function over a list
of items as Ray tasks, retried when a worker dies, results in item order. Nothing imports Ray unless a
command was given ``--ray``: without it every command runs in its own process as before.
"""
