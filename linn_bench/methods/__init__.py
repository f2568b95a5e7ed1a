"""Methods: the protocol a method implements, the built-in methods and the registry that finds plugins."""
