"""Errors raised for bad input."""


class InputError(ValueError):
    """Bad input: names the argument, what is wrong with it and what was expected.

    A subclass of `ValueError`, so ``except ValueError`` catches it too.
    """
