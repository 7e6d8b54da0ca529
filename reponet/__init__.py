"""reponet: see README.md."""
