"""Thin command-line layer (argparse); nothing imports it."""
