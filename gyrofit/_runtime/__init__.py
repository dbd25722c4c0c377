"""What gyrofit runs on rather than what it computes: float64 arrays, the cache of compiled
programs, lazily loaded names, files written whole, the packaged data."""
