"""Test harness shared by every test that starts a loop: free instances and ports, processes, fixtures."""
