"""Simple reference implementations the tests check the compiled code against."""
