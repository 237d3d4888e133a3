"""What the API and workers exchange: tile results and the Redis queue protocol."""
