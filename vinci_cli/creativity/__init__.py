"""The creativity wing: the class-model bank, the Torrance-style battery and its report, and
the creativity rewards. It imports every wing below it, never ``cli/``."""
