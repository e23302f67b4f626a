"""The HTTP API's routes, one router per resource (create_app includes them in this order:
scenarios, suites, runs, health, and ui: the web viewer, kept out of the OpenAPI document)."""
