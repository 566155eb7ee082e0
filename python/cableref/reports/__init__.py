"""Reports of a run: read its log, summarise it, plot it, write the HTML page."""
