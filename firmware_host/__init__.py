"""The capture box and the receiver: camera and link drivers, sender and receiver pipelines."""
