"""The experimenter side: access (token, session), the studies, the dashboard, the results and
the CSV export."""
