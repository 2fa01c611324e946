"""The infrastructure the flight stack stands on: parameters, storage, events, command results,
modes, manual input and failure injection."""
