"""One module per resource: assets, jobs, results, events, workers, health, metrics."""
