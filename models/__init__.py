"""The shipped model files, installed as `gomp_data.models` (package data); README.md says how each was made."""
