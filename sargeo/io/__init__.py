"""Readers and writers: the only modules of sargeo that touch files."""
