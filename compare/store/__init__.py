"""The results store: how a stored record is written (atomically), read and checked (provenance), when it may
be reused (fingerprints, reuse, stored_options), and the summaries a rerun rewrites only when they change."""
