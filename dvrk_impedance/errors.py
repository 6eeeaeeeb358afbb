"""Exit statuses shared by every command line tool of the package (one definition)."""

EXIT_FAILED = 1  # ran, but the run or the check failed
EXIT_BAD_INPUT = 2  # refused before starting: bad file, option, topic or value (as argparse)
