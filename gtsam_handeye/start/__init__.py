"""The start of the solve: closed-form solutions and the sample consensus."""
