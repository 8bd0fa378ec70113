"""What every package of the operator side shares: the error root and exit codes,
findings at file:line:column, YAML read with positions, and the units of drawings."""
