"""Benchmarks of the app (beside core/bench/ for the library): ``app`` (frame change and threshold
move timed inside the page), ``labelling`` (edit confirmation, responsiveness during a job) and
``memory`` (server RSS over two plays against the cache budget). Run as ``radarviz bench app|labelling|memory``.
``browser`` drives headless chromium through playwright for these benchmarks and tests/browser/.
Production code never imports this package, and it is not shipped: the wheel leaves it out
(pyproject.toml) and import-linter lets only it import playwright (it needs the repository's
sessions/ and models/ anyway)."""
