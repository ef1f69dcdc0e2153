/* Batch-1 RSSM rollouts in one native call (ropedreamer_core/models/native.py builds and loads it).
 *
 * At batch 1 a forecast step is a chain of matrix-vector products whose weights come from cache,
 * so its cost is bytes of weights read plus per-op overhead. Here the whole rollout runs without
 * returning to Python (the actions' GRU input gates, one matrix product over the plan, come from
 * the caller), the weights are stored as IEEE half floats (fp32 accumulation, fp32
 * activations: half the bytes of fp32), and RopeDreamer-Res runs its two chains on two threads
 * (the paper's RSSM, which has only the latent chain, splits each of its products between two):
 *
 *   latent chain (main thread):  h_{t+1} = GRU(h_t, z_t, a_t),  z_{t+1} = prior mean(h_{t+1})
 *   state chain (second thread): s_{t+1} = step_state(h_{t+1}, z_{t+1}, s_t, a_t)
 *
 * The latent chain never reads the rope, so the state chain follows one step behind, each thread
 * streaming only its own chain's weights (threads are not pinned; on 2 cores the OS keeps them
 * apart). Both chains compute exactly what the
 * PyTorch modules compute (rssm.py, residual_rssm.py), up to rounding.
 *
 * Matrix-vector products: AVX-512 (16 halves at a time), AVX2 with F16C and FMA (8 at a time), or
 * portable C, chosen at compile time by the CPU's flags (-march=native).
 *
 * Layout: every matrix is row-major (n_out, ld) with ld = n_in rounded up to 16 and zero columns
 * beyond n_in; every vector a matrix reads has ld entries, zero beyond n_in.
 */
#include <math.h>
#include <pthread.h>
#include <sched.h>
#include <stdatomic.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#if defined(__AVX512F__) || (defined(__AVX2__) && defined(__F16C__) && defined(__FMA__))
#include <immintrin.h>
#define VECTOR_KERNEL 1
#endif

#define PAD16(n) (((n) + 15) & ~15)

typedef uint16_t half_t; /* IEEE binary16 bit pattern (numpy float16 / torch.float16) */

typedef struct {
    const half_t *w;
    const float *b; /* bias (n_out) or NULL */
    int n_out, n_in;
} Linear;

/* The vector path's types and operations: 16 lanes with AVX-512, 8 with AVX2 + F16C + FMA. */
#if defined(__AVX512F__)
typedef __m512 vec_t;
#define LANES 16
#define VEC_ZERO() _mm512_setzero_ps()
#define VEC_HALVES(p) _mm512_cvtph_ps(_mm256_loadu_si256((const __m256i *)(p)))
#define VEC_FLOATS(p) _mm512_loadu_ps(p)
#define VEC_FMA(a, b, acc) _mm512_fmadd_ps(a, b, acc)
#define VEC_SUM(v) _mm512_reduce_add_ps(v)
#elif defined(VECTOR_KERNEL)
typedef __m256 vec_t;
#define LANES 8
#define VEC_ZERO() _mm256_setzero_ps()
#define VEC_HALVES(p) _mm256_cvtph_ps(_mm_loadu_si128((const __m128i *)(p)))
#define VEC_FLOATS(p) _mm256_loadu_ps(p)
#define VEC_FMA(a, b, acc) _mm256_fmadd_ps(a, b, acc)
#define VEC_SUM(v) sum_lanes(v)
static inline float sum_lanes(__m256 v) {
    __m128 sum = _mm_add_ps(_mm256_castps256_ps128(v), _mm256_extractf128_ps(v, 1));
    sum = _mm_add_ps(sum, _mm_movehl_ps(sum, sum));
    sum = _mm_add_ss(sum, _mm_movehdup_ps(sum));
    return _mm_cvtss_f32(sum);
}
#else
static float half_to_float(half_t h) {
    uint32_t sign = (uint32_t)(h & 0x8000) << 16, exponent = (h >> 10) & 0x1f, mantissa = h & 0x3ff, bits;
    if (exponent == 0x1f) {
        bits = sign | 0x7f800000u | (mantissa << 13);
    } else if (exponent) {
        bits = sign | ((exponent + 112) << 23) | (mantissa << 13);
    } else if (mantissa) { /* subnormal */
        float value = ldexpf((float)mantissa, -24);
        return sign ? -value : value;
    } else {
        bits = sign;
    }
    float value;
    memcpy(&value, &bits, sizeof value);
    return value;
}
#endif

/* y[o] = W[o] x + b[o] (+ y[o] when accumulate) for rows o in [row0, row1); x has PAD16(n_in)
 * entries. Four rows at a time: four independent accumulators share each load of x. */
static void gemv_rows(const Linear *layer, const float *x, float *y, int accumulate, int row0, int row1) {
    const int ld = PAD16(layer->n_in);
    int o = row0;
#if defined(VECTOR_KERNEL)
    for (; o + 4 <= row1; o += 4) {
        const half_t *row = layer->w + (size_t)o * ld;
        vec_t acc0 = VEC_ZERO(), acc1 = VEC_ZERO(), acc2 = VEC_ZERO(), acc3 = VEC_ZERO();
        for (int i = 0; i < ld; i += LANES) {
            const vec_t xv = VEC_FLOATS(x + i);
            acc0 = VEC_FMA(VEC_HALVES(row + i), xv, acc0);
            acc1 = VEC_FMA(VEC_HALVES(row + ld + i), xv, acc1);
            acc2 = VEC_FMA(VEC_HALVES(row + 2 * ld + i), xv, acc2);
            acc3 = VEC_FMA(VEC_HALVES(row + 3 * ld + i), xv, acc3);
        }
        float sums[4] = {VEC_SUM(acc0), VEC_SUM(acc1), VEC_SUM(acc2), VEC_SUM(acc3)};
        for (int k = 0; k < 4; k++) {
            float sum = sums[k] + (layer->b ? layer->b[o + k] : 0.0f);
            y[o + k] = accumulate ? y[o + k] + sum : sum;
        }
    }
    for (; o < row1; o++) {
        const half_t *row = layer->w + (size_t)o * ld;
        vec_t acc = VEC_ZERO();
        for (int i = 0; i < ld; i += LANES) acc = VEC_FMA(VEC_HALVES(row + i), VEC_FLOATS(x + i), acc);
        float sum = VEC_SUM(acc) + (layer->b ? layer->b[o] : 0.0f);
        y[o] = accumulate ? y[o] + sum : sum;
    }
#else
    for (; o < row1; o++) {
        const half_t *row = layer->w + (size_t)o * ld;
        float sum = 0.0f;
        for (int i = 0; i < layer->n_in; i++) sum += half_to_float(row[i]) * x[i];
        if (layer->b) sum += layer->b[o];
        y[o] = accumulate ? y[o] + sum : sum;
    }
#endif
}

static void gemv(const Linear *layer, const float *x, float *y, int accumulate) {
    gemv_rows(layer, x, y, accumulate, 0, layer->n_out);
}

static void elu(float *x, int n) {
    for (int i = 0; i < n; i++) x[i] = x[i] > 0.0f ? x[i] : expm1f(x[i]);
}

static float sigmoid(float x) { return 1.0f / (1.0f + expf(-x)); }

/* ------------------------------------------------------------------ the latent chain */
typedef struct {
    int d_rnn, d_z;
    Linear gru_z;  /* (3 d_rnn, d_z): the z part of the GRU input weights */
    Linear gru_hh; /* (3 d_rnn, d_rnn) with bias_hh */
    Linear prior[3]; /* the prior MLP, its last layer cut to the mean rows (d_z) */
} LatentNet;

/* ------------------------------------------------------------------ the state chain */
typedef struct {
    int n_points, n_modes;   /* n_modes 0: the decoder's output is the change of every point */
    float grasp_width, link; /* link length in normalised units */
    Linear pre_h, pre_z;     /* the decoder's first layer on h and z; pre_h carries the folded bias */
    Linear encoder;          /* the state encoder's first layer (3 L inputs) */
    Linear folded;           /* decoder first layer on the embedding x the encoder's second layer */
    Linear hidden[2];        /* the decoder's two hidden layers */
    Linear out;              /* the decoder's last layer: n_modes x 3 (or 3 L) outputs */
    const float *modes;      /* (L, n_modes) cosine modes, or NULL */
} StateNet;

typedef struct {
    const LatentNet *latent;
    const StateNet *state; /* NULL: latent chain only (the paper's RSSM) */
    int steps;
    const float *actions; /* (steps, 3): segment, dx, dy (normalised) */
    const float *gates;   /* (steps, 3 d_rnn): the actions' GRU input gates incl. bias_ih */
    float *h_out, *z_out; /* (steps, d_rnn), (steps, d_z) */
    float *states_out;    /* (steps, 3 L), with state */
    const float *h0, *z0, *s0;
    _Atomic int ready; /* latent steps done */
} Rollout;

/* Buffers of the latent chain, shared by the threads that split it (h and z double-buffered:
 * a step writes the next while the other thread may still read the current). */
typedef struct {
    float *h[2], *z[2], *gi, *gh, *p1, *p2;
    _Atomic int arrivals; /* barrier arrivals so far, all threads together */
} LatentWork;

/* Spin (then yield) until ``counter`` reaches ``target``; the acquire pairs with the writer's release. */
static void wait_at_least(_Atomic int *counter, int target) {
    for (int spins = 0; atomic_load_explicit(counter, memory_order_acquire) < target; spins++) {
        if (spins > 2000) sched_yield();
#if defined(__x86_64__)
        else __builtin_ia32_pause();
#endif
    }
}

static void barrier(LatentWork *w, int *passed, int parts) {
    if (parts == 1) return;
    const int target = parts * ++*passed;
    atomic_fetch_add_explicit(&w->arrivals, 1, memory_order_acq_rel);
    wait_at_least(&w->arrivals, target);
}

#define SHARE(n, part, parts) ((n) * (part) / (parts))

/* The latent chain, or this thread's share of it: rows [SHARE(n, part), SHARE(n, part + 1)) of
 * every product and the matching GRU units, a barrier wherever the next product needs all rows. */
static void latent_chain(Rollout *r, LatentWork *w, int part, int parts) {
    const LatentNet *net = r->latent;
    const int d = net->d_rnn, dz = net->d_z, width = net->prior[0].n_out;
    const int j0 = SHARE(d, part, parts), j1 = SHARE(d, part + 1, parts);
    const int w0 = SHARE(width, part, parts), w1 = SHARE(width, part + 1, parts);
    const int z0 = SHARE(dz, part, parts), z1 = SHARE(dz, part + 1, parts);
    int passed = 0, cur = 0;
    for (int t = 0; t < r->steps; t++) {
        const float *h = w->h[cur], *z = w->z[cur];
        float *h_next = w->h[1 - cur], *z_next = w->z[1 - cur];
        for (int g = 0; g < 3; g++) {
            memcpy(w->gi + g * d + j0, r->gates + (size_t)t * 3 * d + g * d + j0, (j1 - j0) * sizeof(float));
            gemv_rows(&net->gru_z, z, w->gi, 1, g * d + j0, g * d + j1);
            gemv_rows(&net->gru_hh, h, w->gh, 0, g * d + j0, g * d + j1);
        }
        const float *gi = w->gi, *gh = w->gh;
        for (int j = j0; j < j1; j++) {
            float reset = sigmoid(gi[j] + gh[j]), update = sigmoid(gi[d + j] + gh[d + j]);
            float candidate = tanhf(gi[2 * d + j] + reset * gh[2 * d + j]);
            h_next[j] = candidate + update * (h[j] - candidate);
        }
        barrier(w, &passed, parts);
        gemv_rows(&net->prior[0], h_next, w->p1, 0, w0, w1);
        elu(w->p1 + w0, w1 - w0);
        barrier(w, &passed, parts);
        gemv_rows(&net->prior[1], w->p1, w->p2, 0, w0, w1);
        elu(w->p2 + w0, w1 - w0);
        barrier(w, &passed, parts);
        gemv_rows(&net->prior[2], w->p2, z_next, 0, z0, z1);
        memcpy(r->h_out + (size_t)t * d + j0, h_next + j0, (j1 - j0) * sizeof(float));
        memcpy(r->z_out + (size_t)t * dz + z0, z_next + z0, (z1 - z0) * sizeof(float));
        barrier(w, &passed, parts);
        if (part == 0) atomic_store_explicit(&r->ready, t + 1, memory_order_release);
        cur = 1 - cur;
    }
}


static void state_chain(Rollout *r) {
    const StateNet *net = r->state;
    const LatentNet *latent = r->latent;
    const int n = net->n_points, dim = 3 * n, width = net->encoder.n_out, hidden = net->pre_h.n_out;
    float *s = calloc(PAD16(dim), sizeof(float)), *e1 = calloc(PAD16(width), sizeof(float));
    float *x1 = calloc(PAD16(hidden), sizeof(float)), *x2 = calloc(PAD16(hidden), sizeof(float));
    float *hz = calloc(PAD16(latent->d_rnn) + PAD16(latent->d_z), sizeof(float));
    float *coeff = calloc(PAD16(net->out.n_out), sizeof(float)), *delta = malloc(dim * sizeof(float));
    float *offsets = malloc(dim * sizeof(float));
    float *h = hz, *z = hz + PAD16(latent->d_rnn);
    memcpy(s, r->s0, dim * sizeof(float));
    for (int t = 0; t < r->steps; t++) {
        const float *action = r->actions + 3 * t;
        const int held = (int)action[0]; /* the caller (fast.py) checked it is on the rope */
        /* the embedding does not need the latent: computed before waiting for it */
        gemv(&net->encoder, s, e1, 0);
        elu(e1, width);
        wait_at_least(&r->ready, t + 1);
        memcpy(h, r->h_out + (size_t)t * latent->d_rnn, latent->d_rnn * sizeof(float));
        memcpy(z, r->z_out + (size_t)t * latent->d_z, latent->d_z * sizeof(float));
        gemv(&net->pre_h, h, x1, 0);
        gemv(&net->pre_z, z, x1, 1);
        gemv(&net->folded, e1, x1, 1);
        elu(x1, hidden);
        gemv(&net->hidden[0], x1, x2, 0);
        elu(x2, hidden);
        gemv(&net->hidden[1], x2, x1, 0);
        elu(x1, hidden);
        gemv(&net->out, x1, coeff, 0);
        if (net->modes) {
            const int k_modes = net->n_modes;
            for (int i = 0; i < n; i++)
                for (int j = 0; j < 3; j++) {
                    float sum = 0.0f;
                    for (int k = 0; k < k_modes; k++) sum += net->modes[i * k_modes + k] * coeff[3 * k + j];
                    delta[3 * i + j] = sum;
                }
        } else {
            memcpy(delta, coeff, dim * sizeof(float));
        }
        const float shift[3] = {action[1], action[2], 0.0f};
        float anchor[3], at_held[3];
        for (int j = 0; j < 3; j++) anchor[j] = s[3 * held + j] + shift[j], at_held[j] = delta[3 * held + j];
        if (net->grasp_width > 0.0f)
            for (int i = 0; i < n; i++) {
                float offset = (float)(i - held) / net->grasp_width;
                float bump = expf(-0.5f * offset * offset);
                for (int j = 0; j < 3; j++) delta[3 * i + j] += bump * (shift[j] - at_held[j]);
            }
        /* project onto the rope: keep link directions, set their length, rebuild from the held point */
        for (int j = 0; j < 3; j++) offsets[j] = 0.0f;
        for (int i = 1; i < n; i++) {
            float link[3], norm = 0.0f;
            for (int j = 0; j < 3; j++) {
                link[j] = (s[3 * i + j] + delta[3 * i + j]) - (s[3 * (i - 1) + j] + delta[3 * (i - 1) + j]);
                norm += link[j] * link[j];
            }
            norm = fmaxf(sqrtf(norm), 1e-6f * net->link);
            for (int j = 0; j < 3; j++) offsets[3 * i + j] = offsets[3 * (i - 1) + j] + net->link * link[j] / norm;
        }
        for (int j = 0; j < 3; j++) at_held[j] = offsets[3 * held + j];
        for (int i = 0; i < n; i++)
            for (int j = 0; j < 3; j++) s[3 * i + j] = offsets[3 * i + j] - at_held[j] + anchor[j];
        memcpy(r->states_out + (size_t)t * dim, s, dim * sizeof(float));
    }
    free(s), free(e1), free(x1), free(x2), free(hz), free(coeff), free(delta), free(offsets);
}

static void *state_thread(void *arg) {
    state_chain((Rollout *)arg);
    return NULL;
}

typedef struct {
    Rollout *rollout;
    LatentWork *work;
} LatentShare;

static void *latent_thread(void *arg) {
    LatentShare *share = arg;
    latent_chain(share->rollout, share->work, 1, 2);
    return NULL;
}

/* One batch-1 rollout from the actions' GRU input gates (a matrix product over the whole plan,
 * computed by the caller, who also checks that every action's segment is on the rope). With two
 * threads, RopeDreamer-Res runs the latent and state chains side by side; the RSSM, which has only
 * the latent chain, splits every product of it between the two. */
void rssm_rollout(const LatentNet *latent, const StateNet *state, int steps, const float *actions,
                  const float *gates, const float *h0, const float *z0, const float *s0, float *h_out,
                  float *z_out, float *states_out, int threads) {
    Rollout r = {latent, state, steps, actions, gates, h_out, z_out, states_out, h0, z0, s0, 0};
    const int d = latent->d_rnn, dz = latent->d_z, width = latent->prior[0].n_out;
    LatentWork w = {{calloc(PAD16(d), sizeof(float)), calloc(PAD16(d), sizeof(float))},
                    {calloc(PAD16(dz), sizeof(float)), calloc(PAD16(dz), sizeof(float))},
                    malloc(3 * d * sizeof(float)), malloc(3 * d * sizeof(float)),
                    calloc(PAD16(width), sizeof(float)), calloc(PAD16(width), sizeof(float)), 0};
    memcpy(w.h[0], h0, d * sizeof(float));
    memcpy(w.z[0], z0, dz * sizeof(float));
    pthread_t worker;
    LatentShare share = {&r, &w};
    if (state && threads > 1 && pthread_create(&worker, NULL, state_thread, &r) == 0) {
        latent_chain(&r, &w, 0, 1);
        pthread_join(worker, NULL);
    } else if (!state && threads > 1 && pthread_create(&worker, NULL, latent_thread, &share) == 0) {
        latent_chain(&r, &w, 0, 2);
        pthread_join(worker, NULL);
    } else {
        latent_chain(&r, &w, 0, 1);
        if (state) state_chain(&r);
    }
    free(w.h[0]), free(w.h[1]), free(w.z[0]), free(w.z[1]), free(w.gi), free(w.gh), free(w.p1), free(w.p2);
}

/* sizes of the structs, so the Python side can check its ctypes mirrors */
int rssm_sizeof_latent(void) { return (int)sizeof(LatentNet); }
int rssm_sizeof_state(void) { return (int)sizeof(StateNet); }
