"""Benchmarks of the app (beside core/bench/ for the library): ``app`` (frame change and threshold
move timed inside the page), ``labelling`` (edit confirmation, responsiveness during a job) and
``memory`` (server RSS over two plays against the cache budget). Run as ``radarviz bench app|labelling|memory``.
Production code never imports this package."""
