# FIL Cloud services. At this stage only the simulated world exists, so compose runs its demo; the
# deployment issue adds db (PostgreSQL), redis, web (gunicorn), worker (Celery), init, flower and robots.
services:
  sim-demo:
    build: .
    command: ["fil-sim", "demo", "--out", "/results/sim-demo"]
    environment:
      MPLBACKEND: Agg
    volumes:
      - results:/results

volumes:
  results:
