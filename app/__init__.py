"""pamlab service and command line: everything around pamcore that talks to the world."""
