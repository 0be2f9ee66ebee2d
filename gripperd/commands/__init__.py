"""The gripperd command line: one module per subcommand."""
