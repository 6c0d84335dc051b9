/* A flexinv client and trajectory subscriber written against Eclipse Cyclone DDS (C API), with
 * the types generated from idl/flexinv.idl by Cyclone's idlc: what another vendor's controller
 * needs to talk to flexinv (docs/service.md, "Other DDS implementations").
 *
 *   cyclone_client request DOMAIN MODEL.yaml METHOD OUTPUT PATH_YAML RATE TRAJECTORY_ID OUT.bin
 *       sends one Request (the model as YAML text) and waits for its Reply: prints its status,
 *       message and trajectory shape, and writes the trajectory's doubles (row-major) to OUT.bin;
 *   cyclone_client subscribe DOMAIN TRAJECTORY_ID OUT.bin
 *       joins flexinv/trajectory (RELIABLE, TRANSIENT_LOCAL: a late joiner gets the last sample
 *       of every id) and writes the data of TRAJECTORY_ID to OUT.bin;
 *   cyclone_client publish DOMAIN TRAJECTORY_ID MODEL_HASH METHOD TRAJECTORY.csv SECONDS
 *       publishes a trajectory (a `flexinv solve -o` CSV: header of column names, then rows) on
 *       flexinv/trajectory as another planner would, and keeps it there for SECONDS (a
 *       TRANSIENT_LOCAL writer serves late joiners while it lives): what flexinv-controller plays.
 *
 * Exit status 0 on success, 1 on a reply that is not ok, 2 on a usage or DDS error, 3 on a
 * timeout (30 s). Loopback only when run with CYCLONEDDS_URI pointing at a loopback
 * configuration (tests/cyclone_loopback.xml). */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#include "dds/dds.h"
#include "flexinv.h"

static char* read_file(const char* name) {
  FILE* f = fopen(name, "rb");
  if (!f) return NULL;
  fseek(f, 0, SEEK_END);
  long n = ftell(f);
  fseek(f, 0, SEEK_SET);
  char* s = malloc((size_t)n + 1);
  if (s && fread(s, 1, (size_t)n, f) != (size_t)n) {
    free(s);
    s = NULL;
  }
  if (s) s[n] = 0;
  fclose(f);
  return s;
}

static int write_matrix(const char* name, const flexinv_msgs_Matrix* m) {
  FILE* f = fopen(name, "wb");
  if (!f) return 0;
  size_t n = m->data._length;
  int ok = fwrite(m->data._buffer, sizeof(double), n, f) == n;
  return fclose(f) == 0 && ok;
}

/* The QoS flexinv uses on every topic: RELIABLE; requests, cancels and replies KEEP_ALL and
 * VOLATILE; the trajectory KEEP_LAST 1 per id and TRANSIENT_LOCAL. */
static dds_qos_t* qos(int keep_all, int transient_local) {
  dds_qos_t* q = dds_create_qos();
  dds_qset_reliability(q, DDS_RELIABILITY_RELIABLE, DDS_SECS(10));
  if (keep_all)
    dds_qset_history(q, DDS_HISTORY_KEEP_ALL, 0);
  else
    dds_qset_history(q, DDS_HISTORY_KEEP_LAST, 1);
  dds_qset_durability(q,
                      transient_local ? DDS_DURABILITY_TRANSIENT_LOCAL : DDS_DURABILITY_VOLATILE);
  return q;
}

static double now(void) {
  struct timespec t;
  clock_gettime(CLOCK_MONOTONIC, &t);
  return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

static int request(dds_entity_t pp, char** argv) {
  char* model = read_file(argv[3]);
  if (!model) {
    fprintf(stderr, "cannot read %s\n", argv[3]);
    return 2;
  }
  dds_entity_t rq_t =
      dds_create_topic(pp, &flexinv_msgs_Request_desc, "flexinv/request", NULL, NULL);
  dds_entity_t rp_t = dds_create_topic(pp, &flexinv_msgs_Reply_desc, "flexinv/reply", NULL, NULL);
  dds_qos_t* q = qos(1, 0);
  dds_entity_t w = dds_create_writer(pp, rq_t, q, NULL);
  dds_entity_t r = dds_create_reader(pp, rp_t, q, NULL);
  dds_delete_qos(q);
  if (w < 0 || r < 0) return 2;
  /* Wait for a server's request reader (the server answers what it reads) and for its reply
     writer: the reply is volatile, and a reader that learns of the writer only after the reply
     was written does not get it (the server waits for its side of the match, this for ours). */
  dds_set_status_mask(w, DDS_PUBLICATION_MATCHED_STATUS);
  dds_set_status_mask(r, DDS_SUBSCRIPTION_MATCHED_STATUS);
  const double t0 = now();
  for (;;) {
    dds_publication_matched_status_t st;
    dds_subscription_matched_status_t sr;
    dds_get_publication_matched_status(w, &st);
    dds_get_subscription_matched_status(r, &sr);
    if (st.current_count > 0 && sr.current_count > 0) break;
    if (now() - t0 > 30) {
      fprintf(stderr, "no flexinv server matched within 30 s (request reader %d, reply writer %d)\n",
              (int)st.current_count, (int)sr.current_count);
      return 3;
    }
    dds_sleepfor(DDS_MSECS(20));
  }
  char id[64];
  snprintf(id, sizeof id, "cyclone-%ld", (long)getpid());
  char* outputs[1] = {argv[5]};
  flexinv_msgs_Request msg;
  memset(&msg, 0, sizeof msg);
  msg.request_id = id;
  msg.client_id = id;
  msg.target_server = "";
  msg.trajectory_id = argv[8];
  msg.model_yaml = model;
  msg.model_name = "";
  msg.method = argv[4];
  msg.outputs._length = msg.outputs._maximum = 1;
  msg.outputs._buffer = outputs;
  msg.path_yaml = argv[6];
  msg.sample_rate = atof(argv[7]);
  msg.options_yaml = "";
  msg.method_options_yaml = "";
  if (dds_write(w, &msg) < 0) return 2;
  void* samples[1] = {NULL};
  dds_sample_info_t info[1];
  while (now() - t0 < 60) {
    int n = dds_take(r, samples, info, 1, 1);
    if (n > 0 && info[0].valid_data) {
      const flexinv_msgs_Reply* rep = samples[0];
      if (strcmp(rep->request_id, id) == 0) {
        printf("status %s\nmessage %s\nserver %s\ntrajectory_id %s\nrows %u\ncols %u\n",
               rep->status, rep->message, rep->server_id, rep->trajectory_id, rep->trajectory.rows,
               rep->trajectory.cols);
        int ok = strcmp(rep->status, "ok") == 0;
        if (ok && !write_matrix(argv[9], &rep->trajectory)) return 2;
        dds_return_loan(r, samples, n);
        free(model);
        return ok ? 0 : 1;
      }
    }
    if (n > 0) dds_return_loan(r, samples, n);
    samples[0] = NULL;
    dds_sleepfor(DDS_MSECS(5));
  }
  fprintf(stderr, "no reply within 60 s\n");
  return 3;
}

static int subscribe(dds_entity_t pp, char** argv) {
  dds_entity_t t =
      dds_create_topic(pp, &flexinv_msgs_Trajectory_desc, "flexinv/trajectory", NULL, NULL);
  dds_qos_t* q = qos(0, 1);
  dds_entity_t r = dds_create_reader(pp, t, q, NULL);
  dds_delete_qos(q);
  if (r < 0) return 2;
  void* samples[16] = {NULL};
  dds_sample_info_t info[16];
  const double t0 = now();
  while (now() - t0 < 30) {
    int n = dds_take(r, samples, info, 16, 16);
    for (int i = 0; i < n; ++i) {
      const flexinv_msgs_Trajectory* s = samples[i];
      if (info[i].valid_data && strcmp(s->trajectory_id, argv[3]) == 0) {
        printf("trajectory_id %s\nmethod %s\nmodel_hash %s\nrows %u\ncols %u\n", s->trajectory_id,
               s->method, s->model_hash, s->data.rows, s->data.cols);
        int ok = write_matrix(argv[4], &s->data);
        dds_return_loan(r, samples, n);
        return ok ? 0 : 2;
      }
    }
    if (n > 0) dds_return_loan(r, samples, n);
    for (int i = 0; i < 16; ++i) samples[i] = NULL;
    dds_sleepfor(DDS_MSECS(10));
  }
  fprintf(stderr, "no trajectory %s within 30 s\n", argv[3]);
  return 3;
}

/* The CSV's header as column names and its rows as row-major doubles. */
static int read_csv(const char* name, flexinv_msgs_Matrix* m) {
  char* text = read_file(name);
  if (!text) return 0;
  char* body = strchr(text, '\n');
  if (!body) return 0;
  *body++ = 0;
  unsigned cols = 1;
  for (const char* c = text; *c; ++c) cols += *c == ',';
  m->columns._buffer = dds_alloc(cols * sizeof(char*));
  m->units._buffer = dds_alloc(cols * sizeof(char*));
  m->columns._length = m->columns._maximum = m->units._length = m->units._maximum = cols;
  m->columns._release = m->units._release = true;
  char* save = NULL;
  unsigned j = 0;
  for (char* tok = strtok_r(text, ",\r", &save); tok && j < cols;
       tok = strtok_r(NULL, ",\r", &save), ++j) {
    m->columns._buffer[j] = dds_string_dup(tok);
    m->units._buffer[j] = dds_string_dup("");
  }
  size_t cap = 1024, n = 0;
  double* data = malloc(cap * sizeof(double));
  for (char* p = body; *p;) {
    char* end;
    const double v = strtod(p, &end);
    if (end == p) {
      ++p;
      continue;
    }
    if (n == cap) data = realloc(data, (cap *= 2) * sizeof(double));
    data[n++] = v;
    p = end;
  }
  m->data._buffer = dds_alloc(n * sizeof(double));
  memcpy(m->data._buffer, data, n * sizeof(double));
  m->data._length = m->data._maximum = (uint32_t)n;
  m->data._release = true;
  m->rows = (uint32_t)(n / cols);
  m->cols = cols;
  m->name = dds_string_dup("trajectory");
  free(data);
  free(text);
  return n % cols == 0 && n > 0;
}

static int publish(dds_entity_t pp, char** argv) {
  dds_entity_t t =
      dds_create_topic(pp, &flexinv_msgs_Trajectory_desc, "flexinv/trajectory", NULL, NULL);
  dds_qos_t* q = qos(0, 1);
  dds_entity_t w = dds_create_writer(pp, t, q, NULL);
  dds_delete_qos(q);
  if (w < 0) return 2;
  flexinv_msgs_Trajectory msg;
  memset(&msg, 0, sizeof msg);
  if (!read_csv(argv[6], &msg.data)) {
    fprintf(stderr, "cannot read the trajectory CSV %s\n", argv[6]);
    return 2;
  }
  msg.trajectory_id = argv[3];
  msg.request_hash = "";
  msg.method = argv[5];
  msg.model_name = "";
  msg.model_hash = argv[4];
  if (dds_write(w, &msg) < 0) return 2;
  printf("published %s: %u rows x %u columns\n", argv[3], msg.data.rows, msg.data.cols);
  fflush(stdout);
  dds_sleepfor(DDS_SECS(atoi(argv[7])));
  return 0;
}

int main(int argc, char** argv) {
  const int is_request = argc == 10 && strcmp(argv[1], "request") == 0;
  const int is_subscribe = argc == 5 && strcmp(argv[1], "subscribe") == 0;
  const int is_publish = argc == 8 && strcmp(argv[1], "publish") == 0;
  if (!is_request && !is_subscribe && !is_publish) {
    fprintf(
        stderr,
        "usage: %s request DOMAIN MODEL.yaml METHOD OUTPUT PATH_YAML RATE TRAJECTORY_ID OUT.bin\n"
        "       %s subscribe DOMAIN TRAJECTORY_ID OUT.bin\n"
        "       %s publish DOMAIN TRAJECTORY_ID MODEL_HASH METHOD TRAJECTORY.csv SECONDS\n",
        argv[0], argv[0], argv[0]);
    return 2;
  }
  dds_entity_t pp = dds_create_participant((dds_domainid_t)atoi(argv[2]), NULL, NULL);
  if (pp < 0) {
    fprintf(stderr, "cannot create a participant: %s\n", dds_strretcode(-pp));
    return 2;
  }
  const int rc = is_request     ? request(pp, argv)
                 : is_subscribe ? subscribe(pp, argv)
                                : publish(pp, argv);
  dds_delete(pp);
  return rc;
}
