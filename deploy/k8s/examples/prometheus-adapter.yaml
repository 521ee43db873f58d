# The rule of prometheus-adapter that serves the worker autoscaler's queue metric (worker.yaml)
# on the external metrics API. An example, applied apart: it goes into the adapter's own
# namespace, and the adapter must read it, e.g. with its Helm chart's `rules.existing` set to
# this ConfigMap's name (that replaces the chart's other rules: if the adapter serves more,
# add the rule below to its `rules.external` instead). docs/DEPLOY.md, "Autoscaling the
# workers".
#
# Prometheus scrapes the API pods by their prometheus.io/* annotations (api.yaml) and must
# label each series with the pod's namespace as `namespace` (a relabeling of
# __meta_kubernetes_namespace): the adapter keeps to the series of the HPA's namespace
# through it. A scrape job that writes another label name needs it here instead.
apiVersion: v1
kind: ConfigMap
metadata:
  name: crdesign-prometheus-adapter
  labels:
    app.kubernetes.io/part-of: crdesign
data:
  config.yaml: |
    externalRules:
      # Evaluation messages waiting for a worker. Every API pod reads the same number from
      # Redis, so the pods' series are one value reported twice or more: max, not sum.
      - seriesQuery: 'crdesign_pending_messages{namespace!=""}'
        resources:
          overrides:
            namespace: {resource: namespace}
        name:
          matches: ^crdesign_pending_messages$
          as: crdesign_pending_messages
        metricsQuery: max(<<.Series>>{<<.LabelMatchers>>})
