"""The published forms of the study: the report writer, its figures, the HTML page and the staleness check."""
