"""The HTTP API's routes, one router per resource (create_app includes them in this order:
scenarios, suites, runs, health)."""
