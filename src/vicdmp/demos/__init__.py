"""The project's demonstrations: reading recorded ones, generating its own, their statistics."""
