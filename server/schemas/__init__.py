"""Request and response models: the REST contract as the OpenAPI document shows it."""
