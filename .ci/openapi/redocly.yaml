# Redocly's linter on the served OpenAPI document (.ci/openapi-check): its recommended rules, none
# turned off; warnings fail the check as errors do.
extends:
  - recommended
