"""The rules of the service, callable without HTTP."""
