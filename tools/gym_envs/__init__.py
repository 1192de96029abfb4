"""Small gymnasium environments of the project's own, for the bridge's tests."""
