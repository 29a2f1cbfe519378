"""Built-in plant families, each a builder from a validated model file."""
