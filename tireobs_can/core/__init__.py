"""The numeric core: the sliding-mode observers (float and fixed point), the compiled kernel, the
four-wheel fusion and the estimate types. Imports numpy and the errors only: no CAN, no DBC, no
YAML, no clock; time is an argument of every step."""
