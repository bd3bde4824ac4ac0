FROM python:3.11-slim-bookworm
RUN apt-get update && apt-get install -y --no-install-recommends \
        libegl1 libegl-mesa0 libgl1-mesa-dri libosmesa6 git \
    && rm -rf /var/lib/apt/lists/*
WORKDIR /app
COPY pyproject.toml README.md alembic.ini ./
COPY server server
COPY worker worker
COPY sim sim
COPY dexprefs dexprefs
COPY frontend frontend
COPY migrations migrations
RUN pip install --no-cache-dir --extra-index-url https://download.pytorch.org/whl/cpu -e .
ENV MUJOCO_GL=egl
EXPOSE 8000
CMD ["dexprefs", "serve", "--host", "0.0.0.0", "--port", "8000"]
