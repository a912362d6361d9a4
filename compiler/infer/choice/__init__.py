"""What to try next: the stored per-point choice NEXT answers from (``next_trial``), the value
of a trial — the query-weighted expected drop of the held-out log loss over the parent sets'
posterior (``trial_value``) — and its adapter into the table's next block (``trial_table``).
See docs/follow.md."""
