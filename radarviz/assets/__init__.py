"""Assets built in code (no binary files)."""
