"""What every package shares: options, outcomes, results, the request's budget, errors, file opening."""
