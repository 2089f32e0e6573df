"""What only researchers run: evaluations and reproductions of geometry, localisation and rides."""
