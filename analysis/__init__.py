"""The programs that turn records (results/) into tables, figures and verdicts, and the investigations behind
them; each runs as `python analysis/<name>.py`."""
