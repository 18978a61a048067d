"""GUI panels, one module each. A panel builds its controls in ``__init__(app)``; its callbacks only
record changes through the app; ``update(result)`` (optional) refreshes what it shows on each draw."""
