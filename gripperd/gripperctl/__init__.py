"""gripperctl: the operators' command line (jogging, status, recording); see issue #5."""
