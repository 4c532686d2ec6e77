"""Mission files, validation, built-in scenarios and the ``phantom`` command line."""
