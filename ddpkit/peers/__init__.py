"""Reference ("peer") implementations of the benchmark problems in other libraries."""
