"""The paper's evaluation: drives with and without assistance, their metrics, tables and plots."""
