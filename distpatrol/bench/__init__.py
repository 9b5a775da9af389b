"""`distpatrol bench ...`: throughput benchmarks that print one JSON object on their last line."""
