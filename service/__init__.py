"""clfarm control plane: the scene contract, jobs, the queue protocol, storage, the HTTP API and the CLI."""

__version__ = "0.1.0"
