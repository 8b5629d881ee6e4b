"""What every part of the server shares: settings, the database (engine, models, migrations),
the API schemas, the study configuration and the HTTP middleware."""
