"""Shared test set-up: this folder is on sys.path, so tests can `import seed_files`."""
