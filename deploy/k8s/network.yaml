# NetworkPolicies (enforced by the cluster's network plugin, e.g. Calico or Cilium). Every
# crdesign pod starts from "nothing in, nothing out"; then only the API and the workers reach
# Redis, the API takes connections on 8000 (from the ingress controller, a Prometheus
# scraper, ...), and the API and workers may ask the cluster DNS for Redis's address. Other
# pods of the namespace are not touched (these select app.kubernetes.io/part-of: crdesign).
apiVersion: networking.k8s.io/v1
kind: NetworkPolicy
metadata:
  name: crdesign-default-deny
  labels:
    app.kubernetes.io/part-of: crdesign
spec:
  podSelector:
    matchLabels:
      app.kubernetes.io/part-of: crdesign
  policyTypes: ["Ingress", "Egress"]
---
apiVersion: networking.k8s.io/v1
kind: NetworkPolicy
metadata:
  name: redis-from-api-and-workers
  labels:
    app.kubernetes.io/part-of: crdesign
spec:
  podSelector:
    matchLabels:
      app.kubernetes.io/name: redis
  policyTypes: ["Ingress"]
  ingress:
    - from:
        - podSelector:
            matchLabels:
              app.kubernetes.io/name: crdesign-api
        - podSelector:
            matchLabels:
              app.kubernetes.io/name: crdesign-worker
      ports:
        - protocol: TCP
          port: 6379
---
apiVersion: networking.k8s.io/v1
kind: NetworkPolicy
metadata:
  name: crdesign-api-http
  labels:
    app.kubernetes.io/part-of: crdesign
spec:
  podSelector:
    matchLabels:
      app.kubernetes.io/name: crdesign-api
  policyTypes: ["Ingress"]
  ingress:
    # from anywhere: narrow it to your ingress controller's namespace if you like, e.g.
    #   from: [{namespaceSelector: {matchLabels: {kubernetes.io/metadata.name: ingress-nginx}}}]
    - ports:
        - protocol: TCP
          port: 8000
---
apiVersion: networking.k8s.io/v1
kind: NetworkPolicy
metadata:
  name: crdesign-to-redis-and-dns
  labels:
    app.kubernetes.io/part-of: crdesign
spec:
  podSelector:
    matchExpressions:
      - key: app.kubernetes.io/name
        operator: In
        values: ["crdesign-api", "crdesign-worker"]
  policyTypes: ["Egress"]
  egress:
    - to:
        - podSelector:
            matchLabels:
              app.kubernetes.io/name: redis
      ports:
        - protocol: TCP
          port: 6379
    # the cluster DNS (CoreDNS and kube-dns pods carry k8s-app: kube-dns); a cluster whose
    # DNS runs elsewhere (a node-local cache) needs its address here instead
    - to:
        - namespaceSelector: {}
          podSelector:
            matchLabels:
              k8s-app: kube-dns
      ports:
        - protocol: UDP
          port: 53
        - protocol: TCP
          port: 53
