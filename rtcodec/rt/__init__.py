"""The rigid-transform basis: the paper's maths on arrays, no bytes, no files."""
