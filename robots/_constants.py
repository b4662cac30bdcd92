"""Physical constants every package shares."""

#: Standard gravity, the magnitude of the gravity every model and simulator uses. [m/s²]
GRAVITY = 9.81
