"""Vinci studio: draw together with Vinci in a browser; every stroke kept in SQLite."""
