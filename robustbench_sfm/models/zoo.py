"""The bundled model zoo, registered through the same registry a plugin uses."""
