"""HTTP routes: schema in, service call, schema out."""
